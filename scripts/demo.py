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
  beside the paper's and writes the work-loop plots to demo-output/ (or
  --out).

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
NODES = {"sim_node": "legdrop_sim", "analysis_node": "legdrop_analysis"}


def executable(name: str, install_base: Path | None) -> Path:
    if install_base is None:
        return BIN / name
    package = NODES[name]
    return install_base / package / "lib" / package / name


def start(name: str, args: list[str], install_base: Path | None, log: Path) -> subprocess.Popen:
    path = executable(name, install_base)
    if not path.exists():
        raise FileNotFoundError(f"demo: no executable {path}")
    with open(log, "wb") as out:
        return subprocess.Popen(
            [str(path), "--ros-args", *args], stdout=out, stderr=subprocess.STDOUT,
            env=dict(os.environ),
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
    from diagnostic_msgs.msg import DiagnosticStatus
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from legdrop_analysis.analyze import composition_table
    from legdrop_analysis.composition import compose
    from legdrop_analysis.drop_messages import figures_of, results_from_messages
    from legdrop_analysis.offline import AnalysedDrop
    from legdrop_analysis.plots import write_plots
    from legdrop_daq.contract import DROP_TOPIC, RESULT_QOS, WORK_LOOP, WORK_LOOP_TOPIC, rclpy_qos
    from legdrop_daq.ros_sandbox import spin_until
    from legdrop_sim.campaign import simulate_campaign

    rclpy.init()
    node = rclpy.create_node("legdrop_demo")
    drops, loops, clock = [], [], {"t": 0.0}
    truth = {}  # t_touch_down (stamp clock) -> true loop area

    def on_drop(msg):
        drops.append(msg)
        f = figures_of(msg)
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
        print(line, flush=True)

    node.create_subscription(DiagnosticStatus, DROP_TOPIC, on_drop, rclpy_qos(RESULT_QOS))
    node.create_subscription(
        Float64MultiArray, WORK_LOOP_TOPIC, lambda m: loops.append(WORK_LOOP.from_msg(m)),
        rclpy_qos(RESULT_QOS),
    )  # fmt: skip
    node.create_subscription(
        Clock, "/clock", lambda m: clock.update(t=m.clock.sec + m.clock.nanosec * 1e-9), 10
    )
    analysis = start("analysis_node", params(use_sim_time="true"), install_base,
                     tmp / "analysis_node.log")  # fmt: skip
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
            sim = start(
                "sim_node",
                params(
                    setup=setup,
                    mode=mode,
                    trials=trials,
                    seed=k,
                    speed=SPEED,
                    start_time_s=repr(t_next),
                    wait_for_subscribers=1,
                ),
                install_base,
                tmp / f"sim_node_{k}.log",
            )
            spin_until([node], lambda sim=sim: sim.poll() is not None, 120.0)
            if sim.poll() != 0:
                log = (tmp / f"sim_node_{k}.log").read_text()[-2000:]
                print(f"demo: FAILED, sim_node exited with {sim.poll()}:\n{log}", file=sys.stderr)
                return 1
            t_next = clock["t"] + 1.0
        spin_until([node], lambda: len([d for d in drops if figures_of(d)["bounce"] == 0])
                   >= expected, 10.0)  # fmt: skip
        results = results_from_messages(drops, loops)
        firsts = [r for r in results if r.bounce == 0]
        print("\ncomposition (DESIGN.md 2), mean ± std (trials):")
        rows = compose(results)
        print(composition_table(rows))
        print(beside_the_paper(rows))
        written = write_plots(out, [AnalysedDrop("live", "", r) for r in results], rows)
        print(f"\ndemo: work-loop plots written to {out.resolve()}:"
              + "".join(f"\n  {p.name}" for p in written))  # fmt: skip
        if len(firsts) != expected:
            print(f"demo: FAILED, {len(firsts)} of {expected} drops analysed", file=sys.stderr)
            status = 1
        else:
            print(f"demo: OK: {expected} simulated drops analysed live in"
                  f" {time.monotonic() - started:.0f} s")  # fmt: skip
    finally:
        stop(analysis)
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
