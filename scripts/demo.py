#!/usr/bin/env python3
"""make demo: a short simulated campaign through the live analysis.

- analysis_node (legdrop_analysis) runs with use_sim_time;
- sim_node (legdrop_sim) publishes, one campaign after the other on one
  simulated clock and faster than real time (with /clock), a few free and
  slow drops of the paper's four setups (at the orifices of its table) on
  the hardware topics, as the encoder node, the force bridge and the
  condition node would;
- this script listens to legdrop/drop and legdrop/work_loop, prints each
  drop's energies as the analysis publishes them next to the simulator's
  true loop area, and at the end prints the composition table (DESIGN.md 2)
  beside the paper's;
- legdrop-record records the session's streams, legdrop-sim writes a bag of
  isolated damper drops beside it, and ``legdrop-analyze --plots`` makes the
  paper's figures of both in demo-output/ (or --out): work loops, GRF and
  impulse, the damper's force against speed, the composition.

All of it runs in a private ROS 2 session (own domain ID, discovery on this
machine only). Exit status 0 when every simulated drop was found and
analysed. With ``--install-base DIR`` it starts the executables of a colcon
install (DIR/<package>/lib/<package>/<node>, where ``ros2 run`` finds them);
.ci/run uses this to prove the colcon install.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
#: (setup, mode, trials): spring_only gives E_impact, the dampers E_viscous.
CAMPAIGN = (
    ("spring_only", "free", 3),
    ("spring_only", "slow", 2),
    ("diaphragm", "free", 2),
    ("diaphragm", "slow", 2),
    ("hydraulic_1214H", "free", 3),
    ("hydraulic_1214H", "slow", 2),
    ("hydraulic_1210M", "free", 2),
    ("hydraulic_1210M", "slow", 2),
)
SPEED = 4.0
#: executable -> its package (where a colcon install has it)
NODES = {
    "sim_node": "legdrop_sim",
    "analysis_node": "legdrop_analysis",
    "legdrop-record": "legdrop_daq",
    "legdrop-sim": "legdrop_sim",
    "legdrop-analyze": "legdrop_analysis",
}
#: what legdrop-record keeps of the session: the inputs of the analysis
RECORDED = ("legdrop/encoder/samples", "legdrop/force/samples", "legdrop/condition")


def executable(name: str, install_base: Path | None) -> Path:
    if install_base is None:
        return BIN / name
    package = NODES[name]
    return install_base / package / "lib" / package / name


def start(
    name: str, args: list[str], install_base: Path | None, log: Path, ros_args: bool = True
) -> subprocess.Popen:
    path = executable(name, install_base)
    if not path.exists():
        raise FileNotFoundError(f"demo: no executable {path}")
    with open(log, "wb") as out:
        return subprocess.Popen(
            [str(path), *(["--ros-args"] if ros_args else []), *args], stdout=out,
            stderr=subprocess.STDOUT, env=dict(os.environ),
        )  # fmt: skip


def params(**values: object) -> list[str]:
    """``-p name:=value`` arguments."""
    out: list[str] = []
    for name, value in values.items():
        out += ["-p", f"{name}:={value}"]
    return out


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--install-base", type=Path, help="a colcon install folder")
    parser.add_argument("--out", type=Path, default=Path("demo-output"), help="plots folder")
    options = parser.parse_args()

    from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env

    with reserve_domain_id() as lease, tempfile.TemporaryDirectory(prefix="legdrop-demo-") as tmp:
        os.environ.update(sandbox_env(lease.domain_id, Path(tmp) / "ros_log"))
        print(f"demo: ROS_DOMAIN_ID={lease.domain_id}, discovery on this machine only", flush=True)
        return run(Path(tmp), options.install_base, options.out)


def beside_the_paper(rows: list) -> str:
    """The simulated composition beside the paper's table (DESIGN.md 2), mJ."""
    from legdrop_sim.identify import PAPER_TABLE, table_tolerance_mj

    names = ("e_effective", "e_cfriction", "e_impact", "e_viscous")
    lines = ["\nbeside the paper's (mJ, simulated / paper; '!' off by more than 8 % or 5 mJ):",
             f"  {'setup':22}" + "".join(f"{n[2:]:>18}" for n in names)]  # fmt: skip
    for row in rows:
        label = row.setup + (f"/{row.orifice}" if row.orifice else "")
        paper = PAPER_TABLE.get(label)
        if paper is None:
            continue
        cells = []
        for name, p in zip(names, paper, strict=True):
            mean = getattr(row, name).mean
            if mean is None:
                cells.append(f"{'-':>9} / {p:4.0f}   ")
                continue
            far = abs(1e3 * mean - p) > table_tolerance_mj(p)
            cells.append(f"{1e3 * mean:9.1f} / {p:4.0f} {'!' if far else ' '} ")
        lines.append(f"  {label:22}" + "".join(cells))
    return "\n".join(lines)


def run(tmp: Path, install_base: Path | None, out: Path) -> int:
    import rclpy

    from legdrop_analysis.analyze import composition_table
    from legdrop_analysis.composition import compose
    from legdrop_analysis.drop_messages import figures_of, results_from_messages
    from legdrop_daq.ros_sandbox import spin_until
    from legdrop_sim.campaign import simulate_campaign

    rclpy.init()
    node = rclpy.create_node("legdrop_demo")
    drops, loops, clock = [], [], {"t": 0.0}
    truth = {}  # t_touch_down (stamp clock) -> true loop area

    listen(node, drops, loops, clock, truth)
    analysis = start("analysis_node", params(use_sim_time="true"), install_base,
                     tmp / "analysis_node.log")  # fmt: skip
    recorder = start("legdrop-record", [str(tmp / "session"), "--topics", *RECORDED],
                     install_base, tmp / "legdrop-record.log", ros_args=False)  # fmt: skip
    # (the recorder's subscriptions first, so that the session is whole)
    spin_until([node], lambda: "recording" in (tmp / "legdrop-record.log").read_text(), 30.0)
    status = 0
    started = time.monotonic()
    t_next = time.time()
    expected = 0
    try:
        for k, (setup, mode, trials) in enumerate(CAMPAIGN):
            print(f"demo: {trials} {mode} drops of {setup} (simulated, {SPEED:g} x real time)",
                  flush=True)  # fmt: skip
            # the same campaign as sim_node's, for the true figures (same seed)
            for d in simulate_campaign(setup, mode, trials, 0.14, seed=k).drops:
                truth[t_next + d.t_touch_down_s] = d.e_loop_j
            expected += trials
            # (the first drop waits for both listeners of the batches: the
            # recorder and the analysis node)
            args = params(setup=setup, mode=mode, trials=trials, seed=k, speed=SPEED,
                          start_time_s=repr(t_next), wait_for_subscribers=2)  # fmt: skip
            sim = start("sim_node", args, install_base, tmp / f"sim_node_{k}.log")
            spin_until([node], lambda sim=sim: sim.poll() is not None, 120.0)
            if sim.poll() != 0:
                log = (tmp / f"sim_node_{k}.log").read_text()[-2000:]
                print(f"demo: FAILED, sim_node exited with {sim.poll()}:\n{log}", file=sys.stderr)
                return 1
            t_next = clock["t"] + 1.0

        def complete() -> bool:  # every drop, and the work loop of each that has one
            figures = [figures_of(d) for d in drops]
            firsts = sum(f["bounce"] == 0 for f in figures)
            return firsts >= expected and len(loops) >= sum(
                bool(f["work_loop_points"]) for f in figures
            )

        spin_until([node], complete, 10.0)
        results = results_from_messages(drops, loops)
        firsts = [r for r in results if r.bounce == 0]
        print("\ncomposition (DESIGN.md 2), mean ± std (trials):")
        rows = compose(results)
        print(composition_table(rows))
        print(beside_the_paper(rows))
        stop(recorder)
        status = figures(tmp, install_base, out)
        if len(firsts) != expected:
            print(f"demo: FAILED, {len(firsts)} of {expected} drops analysed", file=sys.stderr)
            status = 1
        else:
            print(f"demo: OK: {expected} simulated drops analysed live in"
                  f" {time.monotonic() - started:.0f} s")  # fmt: skip
    finally:
        stop(recorder)
        stop(analysis)
        node.destroy_node()
        rclpy.try_shutdown()
    return status


def listen(node, drops: list, loops: list, clock: dict, truth: dict) -> None:
    """Subscribe the demo's node to the drops (printed as they come), the
    work loops and the simulated clock."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from legdrop_analysis.drop_messages import figures_of
    from legdrop_daq.contract import DROP_TOPIC, RESULT_QOS, WORK_LOOP, WORK_LOOP_TOPIC, rclpy_qos

    def on_drop(msg):
        drops.append(msg)
        print(drop_line(figures_of(msg), truth), flush=True)

    node.create_subscription(DiagnosticArray, DROP_TOPIC, on_drop, rclpy_qos(RESULT_QOS))
    node.create_subscription(
        Float64MultiArray, WORK_LOOP_TOPIC, lambda m: loops.append(WORK_LOOP.from_msg(m)),
        rclpy_qos(RESULT_QOS),
    )  # fmt: skip
    node.create_subscription(
        Clock, "/clock", lambda m: clock.update(t=m.clock.sec + m.clock.nanosec * 1e-9), 10
    )


def drop_line(f: dict, truth: dict[float, float | None]) -> str:
    """One drop as the demo prints it, with the simulator's true loop area
    beside a first contact (``truth``: touch-down stamp -> true area)."""
    line = f"  drop {f['index']}" + (f" bounce {f['bounce']}" if f["bounce"] else "")
    line += f" ({f['setup']}, {f['mode']}): "
    if f["e_effective_j"] is None:
        line += f"no lift-off, E_loading {f['e_loading_j'] * 1e3:.1f} mJ"
    else:
        line += (
            f"E_effective {f['e_effective_j'] * 1e3:6.1f} mJ  (loading"
            f" {f['e_loading_j'] * 1e3:.1f}, return {f['e_return_j'] * 1e3:.1f}),"
            f" peak {f['peak_force_bw']:.1f} BW"
        )
    true = [e for t, e in truth.items() if abs(t - f["t_touch_down_s"]) < 0.05]
    if f["bounce"] == 0 and true and true[0] is not None:
        line += f"  [simulator's true loop {true[0] * 1e3:.1f} mJ]"
    return line


def figures(tmp: Path, install_base: Path | None, out: Path) -> int:
    """The paper's figures of the recorded session and of isolated damper
    drops, with legdrop-analyze --plots; 0 when it made them."""
    runs = [
        ("legdrop-sim", ["bag", str(tmp / "damper"), "--setup", "damper_only", "--mode", "free",
                         "--trials", "3", "--seed", "1"]),
        ("legdrop-analyze", [str(tmp / "session"), str(tmp / "damper"), "--damper-setup",
                             "damper_only", "--plots", str(out), "--no-progress"]),
    ]  # fmt: skip
    for name, args in runs:
        done = subprocess.run(
            [str(executable(name, install_base)), *args], capture_output=True, text=True,
            env=dict(os.environ), timeout=300, check=False,
        )  # fmt: skip
        if done.returncode != 0:
            print(f"demo: FAILED, {name} exited with {done.returncode}:\n{done.stderr[-2000:]}",
                  file=sys.stderr)  # fmt: skip
            return 1
    names = sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".pdf"))
    print(f"\ndemo: the paper's figures (legdrop-analyze --plots), in {out.resolve()}:"
          + "".join(f"\n  {n}" for n in names))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
