"""The whole bench without hardware: one simulated drop sequence through the real nodes.

    legdrop-emulated-bench --setup S [--orifice O] --mode free|slow --trials N [--height H]
                           [--seed K] [--crystal-ppm P] [--truth FILE] [--ros-args ...]

One campaign of the simulator (:func:`legdrop_sim.campaign.simulate_campaign`)
drives both emulated devices at once, on one time axis (the host's clock):

- the emulated AS5311 behind ``encoder_node``'s transfer interface
  (``backend:=emulated``) follows the campaign's true hip height, written as
  a dense trajectory file that the node reads (``emulated_trajectory``,
  ``emulated_start_s``);
- an Arduino stand-in (:mod:`legdrop_daq.arduino_standin`) on a real
  pseudo-terminal samples the campaign's true ground force through the ADC
  of the force channel (with noise), on its own crystal (``crystal_ppm``)
  and with its own micros() start, and ``force_bridge_node`` reads it as it
  reads /dev/ttyACM0;
- ``condition_node`` publishes the campaign's condition.

The three nodes are the real executables, each its own process, talking
over DDS; whatever consumes legdrop/* (the analysis node, a recorder, a
dashboard) sees the hardware topics. The campaign starts ``lead_s`` after
the nodes are started (the leg hangs still until then); :attr:`truth` holds
each drop's true figures with times on the host clock (epoch seconds), which
is the clock of the sample stamps.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from legdrop_daq.arduino_standin import ArduinoStandIn
from legdrop_daq.cli import ArgumentParser, float_range, int_range
from legdrop_daq.contract import DROP_MODES
from legdrop_daq.force_channel import ForceCalibration
from legdrop_sim.campaign import Campaign, DropTruth, simulate_campaign
from legdrop_sim.config import NAMED_SETUPS

#: Calibration of the emulated force channel: 10 N per volt and an amplifier
#: output of 0.25 V at 0 N, so that 5 V spans -2.5 N .. 47.5 N.
EMULATED_CALIBRATION = ForceCalibration(newtons_per_volt=10.0, zero_n=2.5)

#: What each node's log says once it runs.
_READY = {"condition_node": "condition:", "encoder_node": "sampling", "force_bridge_node": "opened"}


@dataclass(frozen=True)
class EmulatedBenchConfig:
    setup: str = "spring_only"
    #: the setup's orifice setting ("" = the one of the paper's table)
    orifice: str = ""
    mode: str = "free"
    trials: int = 3
    height_m: float = 0.14
    mass_kg: float = 0.408
    seed: int = 0
    #: the stand-in's crystal against the host's, and its micros() at start
    crystal_ppm: float = 80.0
    micros_start_us: int = 3_000_000_000
    #: force noise before the ADC, RMS (N)
    force_noise_n: float = 0.05
    calibration: ForceCalibration = EMULATED_CALIBRATION
    #: rate at which the true hip height is written for the emulated chip
    trajectory_rate_hz: float = 50_000.0
    #: time between starting the nodes and the campaign's t = 0; :meth:`EmulatedBench.start`
    #: waits until the nodes run and refuses to go on if that took longer
    lead_s: float = 6.0
    #: SCHED_FIFO priority of the encoder's sampler (0 = normal scheduling),
    #: as on the bench (config/bench.yaml): at normal priority beside the
    #: other nodes the 8 kHz reads come in bursts with holes of milliseconds
    #: (docs/emulated-bench.md). Where the priority is not permitted the node
    #: says so and samples at normal priority.
    encoder_rt_priority: int = 50
    #: The sampler's busy-wait before each deadline (the node's spin_s, its
    #: default): sleeping instead costs less CPU but leaves more reads late
    #: and the force stamps' lag wandering more (docs/emulated-bench.md).
    encoder_spin_s: float = 50e-6
    #: SCHED_FIFO priority of the Arduino stand-in's sending thread (0 =
    #: normal scheduling): like the hardware, it keeps its rate on a busy host.
    standin_rt_priority: int = 60
    #: SCHED_FIFO priority of force_bridge_node's serial reader (0 = normal), as
    #: config/bench.yaml gives it on the bench
    reader_rt_priority: int = 40
    #: niceness of the node processes (given with ``nice -n`` from their start): a
    #: larger share of a busy machine, as config/bench.yaml's ``nice`` gives the
    #: bench's nodes (give the recorder and the analysis the same); 0 = as this
    #: process. Where it is not permitted they run as is.
    node_nice: int = 0
    #: extra ROS arguments for every node (e.g. a namespace remap)
    ros_args: tuple[str, ...] = ()


def write_trajectory(campaign: Campaign, path: Path, rate_hz: float) -> None:
    """The campaign's true hip height, sampled at ``rate_hz``, as .npz (t_s, position_m)."""
    t = np.arange(0.0, campaign.duration_s + 1.0 / rate_hz, 1.0 / rate_hz)
    np.savez(path, t_s=t, position_m=campaign.hip_height(t))


class EmulatedBench:
    """The emulated devices and the acquisition nodes of one campaign.

    ``with EmulatedBench(config) as bench: bench.wait()``; the nodes are
    stopped (SIGINT) when the block ends. ``bin_dir``: where the node
    executables are (default: next to this Python, i.e. the venv's bin).
    """

    def __init__(
        self,
        config: EmulatedBenchConfig,
        *,
        workdir: str | os.PathLike[str] | None = None,
        bin_dir: str | os.PathLike[str] | None = None,
        log_dir: str | os.PathLike[str] | None = None,
    ) -> None:
        self.config = config
        self._tmp = None if workdir else tempfile.TemporaryDirectory(prefix="legdrop-bench-")
        self.workdir = Path(workdir or self._tmp.name)  # type: ignore[union-attr]
        self.bin_dir = Path(bin_dir or Path(sys.executable).parent)
        self.log_dir = Path(log_dir or self.workdir)
        self.campaign = simulate_campaign(
            config.setup, config.mode, config.trials, config.height_m,
            mass_kg=config.mass_kg, seed=config.seed, orifice=config.orifice or None,
        )  # fmt: skip
        self.t0: float | None = None
        self._force_grid: tuple[np.ndarray, np.ndarray] | None = None
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self.standin: ArduinoStandIn | None = None
        self._rng = np.random.default_rng(config.seed + 1)

    # -- the truth on the host clock

    @property
    def truth(self) -> list[DropTruth]:
        """The campaign's drops with their times moved onto the host clock."""
        if self.t0 is None:
            raise RuntimeError("the bench has not started")
        t0 = self.t0
        return [drop.shifted(t0) for drop in self.campaign.drops]

    @property
    def end_time(self) -> float:
        assert self.t0 is not None
        return self.t0 + self.campaign.duration_s

    def hip_height(self, t_host: np.ndarray | float) -> np.ndarray:
        assert self.t0 is not None
        return self.campaign.hip_height(np.asarray(t_host) - self.t0)

    def ground_force(self, t_host: np.ndarray | float) -> np.ndarray:
        assert self.t0 is not None
        return self.campaign.ground_force(np.asarray(t_host) - self.t0)

    # -- running

    def _force_at(self, t_host: np.ndarray) -> np.ndarray:
        # from the force sampled beforehand on the trajectory's grid (20 us at
        # 50 kHz, which resolves the foot's impact pulse of milliseconds to a
        # milli-newton), not from the model (a fraction of a millisecond per
        # sample): the stand-in asks for a burst of samples at a time
        assert self.t0 is not None and self._force_grid is not None
        t, f = self._force_grid
        force = np.interp(np.asarray(t_host, dtype=np.float64) - self.t0, t, f)
        return force + self._rng.normal(0.0, self.config.force_noise_n, np.shape(force))

    def _start(self, name: str, *params: str) -> None:
        args = [str(self.bin_dir / name), "--ros-args", *self.config.ros_args]
        if self.config.node_nice:
            args = ["nice", "-n", str(self.config.node_nice), *args]
        for param in params:
            args += ["-p", param]
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        self.processes[name] = subprocess.Popen(
            args, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ)
        )
        log.close()

    def start(self) -> EmulatedBench:
        cfg = self.config
        grid = np.arange(0.0, self.campaign.duration_s + 1.0 / cfg.trajectory_rate_hz,
                         1.0 / cfg.trajectory_rate_hz)  # fmt: skip
        self._force_grid = (grid, self.campaign.ground_force(grid))
        trajectory = self.workdir / "hip_height.npz"
        write_trajectory(self.campaign, trajectory, cfg.trajectory_rate_hz)
        self.t0 = time.time() + cfg.lead_s
        cal = cfg.calibration
        self.standin = ArduinoStandIn(
            self._force_at,
            calibration=cal,
            link=self.workdir / "ttyFORCE",
            crystal_ppm=cfg.crystal_ppm,
            micros_start_us=cfg.micros_start_us,
            waveform_clock="host",
            seed=cfg.seed,
            vectorized=True,
            rt_priority=cfg.standin_rt_priority,
        ).start()
        condition = self.campaign.condition
        orifice = [f"orifice:={condition.orifice}"] if condition.orifice else []
        self._start(
            "condition_node", f"setup:={condition.setup}", *orifice, f"drop:={condition.drop}",
            f"height_m:={condition.height_m or 0.0}", f"mass_kg:={condition.mass_kg}",
        )  # fmt: skip
        self._start(
            "encoder_node", "backend:=emulated", f"emulated_trajectory:={trajectory}",
            f"emulated_start_s:={self.t0!r}", f"rt_priority:={cfg.encoder_rt_priority}",
            f"spin_s:={cfg.encoder_spin_s!r}",
        )  # fmt: skip
        self._start(
            "force_bridge_node", f"port:={self.standin.port}",
            f"newtons_per_volt:={cal.newtons_per_volt!r}", f"zero_n:={cal.zero_n!r}",
            f"adc_reference_v:={cal.adc_reference_v!r}",
            f"reader_rt_priority:={cfg.reader_rt_priority}",
        )  # fmt: skip
        try:
            late = self.wait_ready(cfg.lead_s + 60.0)
        except RuntimeError:
            self.stop()
            raise
        if late is not None:
            self.stop()
            raise RuntimeError(
                f"the nodes were up {late:.1f} s after the campaign's start (lead_s ="
                f" {cfg.lead_s:g} s): its start would be missing; give a longer lead_s"
                " on a machine this busy"
            )
        return self

    def ready(self) -> bool:
        """True once every node has said it runs (its log's first line of work)."""
        for name, mark in _READY.items():
            log = self.log_dir / f"{name}.log"
            if not log.exists() or mark not in log.read_text(errors="replace"):
                return False
        return True

    def wait_ready(self, timeout_s: float) -> float | None:
        """Wait until the nodes run; how long after the campaign's start that
        was (None: before it). RuntimeError if a node exits or ``timeout_s``
        passes."""
        deadline = time.monotonic() + timeout_s
        while not self.ready():
            name = self.failed()
            if name is not None:
                raise RuntimeError(f"{name} exited: see {self.log_dir / (name + '.log')}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the nodes did not start within {timeout_s:g} s")
            time.sleep(0.05)
        assert self.t0 is not None
        late = time.time() - self.t0
        return late if late > 0 else None

    def failed(self) -> str | None:
        """The name of a node process that has exited, if any."""
        for name, process in self.processes.items():
            if process.poll() is not None:
                return name
        return None

    def wait(self, tail_s: float = 1.0) -> None:
        """Sleep until the campaign has played out (plus ``tail_s``)."""
        while time.time() < self.end_time + tail_s:
            name = self.failed()
            if name is not None:
                raise RuntimeError(f"{name} exited: see {self.log_dir / (name + '.log')}")
            time.sleep(0.1)

    def stop(self) -> None:
        for process in self.processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for process in self.processes.values():
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        if self.standin is not None:
            self.standin.stop()
        if self._tmp is not None:
            self._tmp.cleanup()

    def __enter__(self) -> EmulatedBench:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> int:
    """The command line: its options, one campaign through the nodes, the truth file and
    the exit status; past 80 lines because of the options' declarations."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        k = argv.index("--ros-args")
        argv, ros_args = argv[:k], argv[k + 1 :]
    defaults = EmulatedBenchConfig()
    parser = ArgumentParser(
        prog="legdrop-emulated-bench",
        description="Run one simulated campaign through the real acquisition nodes.",
    )
    parser.add_argument(
        "--orifice", default=defaults.orifice, metavar="SETTING",
        help="the setup's orifice setting (default: the one of the paper's table)",
    )  # fmt: skip
    parser.add_argument(
        "--setup", choices=sorted(NAMED_SETUPS), default=defaults.setup, help="the leg's set-up"
    )
    parser.add_argument(
        "--mode", choices=DROP_MODES, default=defaults.mode,
        help="free: released from --height; slow: lowered by hand",
    )  # fmt: skip
    parser.add_argument(
        "--trials", type=int_range(1, 1000), default=defaults.trials, help="drops in the campaign"
    )
    parser.add_argument(
        "--height", type=float_range(0.0, 1.0, low_open=True), default=defaults.height_m,
        metavar="M", help="free drops: foot clearance at release, m",
    )  # fmt: skip
    parser.add_argument(
        "--mass", type=float_range(0.0, 100.0, low_open=True), default=defaults.mass_kg,
        metavar="KG", help="drop mass, kg",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=int_range(0, 2**32 - 1), default=defaults.seed,
        help="seed of the campaign's variation and noise",
    )  # fmt: skip
    parser.add_argument(
        "--crystal-ppm", type=float_range(-10_000.0, 10_000.0), default=defaults.crystal_ppm,
        metavar="PPM", help="the emulated Arduino's crystal error against the host's clock",
    )  # fmt: skip
    parser.add_argument(
        "--rt-priority", type=int_range(0, 99), default=defaults.encoder_rt_priority,
        help="the encoder sampler's SCHED_FIFO priority; 0 = normal scheduling",
    )  # fmt: skip
    parser.add_argument(
        "--nice", type=int_range(-20, 19), default=defaults.node_nice,
        help="niceness of the node processes; 0 = as this command",
    )  # fmt: skip
    parser.add_argument(
        "--lead", type=float_range(0.0, 600.0), default=defaults.lead_s, metavar="S",
        help="seconds from starting the nodes to the campaign's start (they must be up by then)",
    )  # fmt: skip
    parser.add_argument(
        "--truth", metavar="FILE", help="write the drops' truth (host-clock times) as JSON"
    )
    args = parser.parse_args(argv)
    config = EmulatedBenchConfig(
        setup=args.setup, orifice=args.orifice, mode=args.mode, trials=args.trials,
        height_m=args.height,
        mass_kg=args.mass, seed=args.seed, crystal_ppm=args.crystal_ppm,
        encoder_rt_priority=args.rt_priority, node_nice=args.nice, lead_s=args.lead,
        ros_args=tuple(ros_args),
    )  # fmt: skip
    try:
        bench = EmulatedBench(config)
    except ValueError as exc:
        print(f"legdrop-emulated-bench: {exc}", file=sys.stderr)
        return 2
    print(
        f"legdrop-emulated-bench: {args.trials} {args.mode} drops of {bench.campaign.setup.label},"
        f" {bench.campaign.duration_s:.1f} s, starting in {config.lead_s:g} s", flush=True,
    )  # fmt: skip
    try:
        with bench:
            if args.truth:
                Path(args.truth).write_text(
                    json.dumps([d.to_dict() for d in bench.truth], indent=1) + "\n"
                )
            bench.wait()
    except KeyboardInterrupt:
        return 130
    except RuntimeError as exc:
        print(f"legdrop-emulated-bench: {exc}", file=sys.stderr)
        return 1
    for drop in bench.campaign.drops:
        loop = "" if drop.e_loop_j is None else f", loop {drop.e_loop_j * 1e3:.1f} mJ"
        print(f"  drop {drop.trial}: dissipated {drop.e_dissipated_j * 1e3:.1f} mJ{loop}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
