"""legdrop-sim: the paper's leg model and synthetic bags from the command line.

    legdrop-sim drop --height 0.14 --viscous 100 [--coulomb DC] [--json]
    legdrop-sim calibrate --target-j 0.2 --damper viscous [--height 0.14] [--json]
    legdrop-sim table [--json]
    legdrop-sim bag OUT_DIR --setup hydraulic_1214H [--orifice c] --mode free --trials 10
    legdrop-sim identify [--out FILE] [--check] [--params-file FILE] [--json] [--verbose]

A bad argument exits with status 2 and one line that says what is wrong; a
bag that cannot be written exits with status 1. No tracebacks.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any, NoReturn

from legdrop_daq.cli import HelpFormatter, float_range, int_range, one_line
from legdrop_daq.contract import DROP_MODES
from legdrop_sim.calibration import DAMPER_KINDS, REFERENCE_HEIGHT_M, CalibrationError, calibrate
from legdrop_sim.config import SimConfigError, config_from_parameters, load_parameter_file
from legdrop_sim.drop import Damper, DropError, simulate_drop
from legdrop_sim.leg import Leg, LegError
from legdrop_sim.study import format_table, study_table

PROG = "legdrop-sim"


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


#: Heights (m), masses (kg), energies (J): finite, in the bench's range.
_height = float_range(0.0, 2.0)
_mass = float_range(0.0, 100.0, low_open=True)
_coefficient = float_range(0.0, 1e6)
#: Bag stamps: seconds since the epoch, whose nanoseconds fit rosbag2's
#: signed 64-bit time (to the year 2262), from 0.
_epoch_s = float_range(0.0, 9.2e9)


def _parser() -> _Parser:
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    sub.required = True

    drop = sub.add_parser("drop", help="one drop of the paper's model")
    drop.add_argument("--height", type=_height, required=True, metavar="M",
                      help="foot clearance at release, m")  # fmt: skip
    drop.add_argument("--viscous", type=_coefficient, default=0.0, metavar="DV",
                      help="viscous damper coefficient dv, N s/m")  # fmt: skip
    drop.add_argument("--coulomb", type=_coefficient, default=0.0, metavar="DC",
                      help="Coulomb damper force dc, N")  # fmt: skip
    drop.add_argument("--mass", type=_mass, metavar="KG",
                      help="point mass, kg (default: the paper's 0.408)")  # fmt: skip
    drop.add_argument("--json", action="store_true", help="print the result as JSON")

    cal = sub.add_parser("calibrate", help="damper coefficient for a dissipated energy")
    cal.add_argument("--target-j", type=float_range(0.0, 100.0, low_open=True), required=True,
                     metavar="J", help="energy the drop is to dissipate, J")  # fmt: skip
    cal.add_argument("--damper", choices=DAMPER_KINDS, required=True,
                     help="viscous (dv, N s/m) or coulomb (dc, N)")  # fmt: skip
    cal.add_argument("--height", type=_height, default=REFERENCE_HEIGHT_M, metavar="M",
                     help="foot clearance at release, m (the paper's h0)")  # fmt: skip
    cal.add_argument("--json", action="store_true", help="print the result as JSON")

    table = sub.add_parser("table", help="the study table: viscous against Coulomb damping")
    table.add_argument("--json", action="store_true", help="print the table as JSON")

    bag = sub.add_parser("bag", help="write a rosbag2 bag of simulated drops")
    bag.add_argument("out_dir", help="folder of the new bag (must not exist)")
    bag.add_argument(
        "--setup",
        required=True,
        help="named setup, e.g. spring_only; damper_only: the damper alone (free drops)",
    )
    bag.add_argument(
        "--orifice", metavar="SETTING",
        help="the setup's orifice setting (default: the one of the paper's table;"
        " damper_only: hydraulic_1214H's b)",
    )  # fmt: skip
    bag.add_argument("--mode", choices=DROP_MODES, required=True,
                     help="free: released from --height; slow: lowered by hand")  # fmt: skip
    bag.add_argument("--trials", type=int_range(1, 10_000), required=True, help="drops")
    bag.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                     help="rosbag2 storage")  # fmt: skip
    bag.add_argument(
        "--height", type=_height, metavar="M",
        help="foot clearance at release, m, free drops (default: 0.14; damper_only: 0.05)",
    )  # fmt: skip
    bag.add_argument("--mass", type=_mass, metavar="KG",
                     help="drop mass, kg (default: 0.408; damper_only: 0.28)")  # fmt: skip
    bag.add_argument("--seed", type=int_range(0, 2**32 - 1), default=0,
                     help="seed of the campaign's variation and noise")  # fmt: skip
    bag.add_argument("--params-file", metavar="FILE",
                     help="take the sim_node section of this parameter file")  # fmt: skip
    bag.add_argument("--start", type=_epoch_s, metavar="S",
                     help="first sample's stamp, s since the epoch (default: now)")  # fmt: skip
    bag.add_argument("--truth", metavar="FILE", help="also write the drops' truth as JSON")

    ident = sub.add_parser(
        "identify", help="fit the bench's parameters to the paper's measurements"
    )
    ident.add_argument(
        "--out", metavar="FILE", help="write the identified parameters to this parameter file"
    )
    ident.add_argument(
        "--check", action="store_true", help="no fit: the targets beside the bench's values"
    )
    ident.add_argument(
        "--params-file", metavar="FILE", help="start from the sim_node section of this file"
    )
    ident.add_argument("--json", action="store_true", help="print the residuals as JSON")
    ident.add_argument("--verbose", action="store_true", help="print every fit evaluation")
    return parser


def _drop(args: argparse.Namespace) -> int:
    leg = Leg() if args.mass is None else Leg(mass_kg=args.mass)
    result = simulate_drop(args.height, Damper(args.viscous, args.coulomb), leg)
    if args.json:
        print(json.dumps(result.to_dict()))
        return 0

    def ms(value: float | None) -> str:
        return "-" if value is None else f"{value * 1e3:.2f} ms"

    print(f"drop from {args.height:g} m, dv = {args.viscous:g} N s/m, dc = {args.coulomb:g} N")
    print(f"  E_T               {result.e_total_j * 1e3:10.4f} mJ")
    print(f"  E_D (balance)     {result.e_dissipated_j * 1e3:10.4f} mJ")
    print(f"  E_D (damper)      {result.e_damper_j * 1e3:10.4f} mJ")
    print(f"  lifted off        {'yes' if result.lifted_off else 'no (the leg comes to rest)'}")
    print(
        f"  touch-down        {ms(result.t_touch_down_s)} at {result.touch_down_speed_mps:.4f} m/s"
    )
    print(f"  mid-stance        {ms(result.t_mid_stance_s)}")
    lo = result.lift_off_speed_mps
    print(f"  lift-off          {ms(result.t_lift_off_s)}" + (f" at {lo:.4f} m/s" if lo else ""))
    print(f"  max compression   {result.max_compression_m * 1e3:10.3f} mm")
    print(f"  peak leg force    {result.peak_force_n:10.3f} N at {ms(result.t_peak_force_s)}")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    cal = calibrate(args.target_j, args.damper, args.height)
    if args.json:
        print(json.dumps(cal.to_dict()))
    else:
        print(
            f"{args.damper} damper: {cal.coefficient:.6g} {cal.unit} dissipates"
            f" {cal.e_dissipated_j * 1e3:.4f} mJ in a drop from {args.height:g} m"
        )
    return 0


def _table(args: argparse.Namespace) -> int:
    rows = study_table()
    if args.json:
        print(json.dumps({"rows": [r.to_dict() for r in rows]}, indent=1))
    else:
        print(format_table(rows))
    return 0


def _bag(args: argparse.Namespace) -> int:
    from legdrop_sim.bag import BagError, write_bag
    from legdrop_sim.campaign import simulate_campaign
    from legdrop_sim.damper_drop import DAMPER_SETUP, ISOLATED_DAMPER, simulate_damper_campaign

    params: dict[str, Any] = {}
    if args.params_file:
        params = load_parameter_file(args.params_file)
    for key in ("setup", "mode", "trials", "height_m", "seed", "mass_kg"):
        params.pop(key, None)  # the command line's campaign, the file's bench
    dashboard_rate_hz = float(params.get("dashboard_rate_hz", 100.0))
    config = config_from_parameters(params)
    alone = args.setup == DAMPER_SETUP
    if alone and args.mode != "free":
        raise UsageError(f"{DAMPER_SETUP} drops are free drops (--mode free)")
    # an unknown setup or orifice fails before any work
    config.setup(*(ISOLATED_DAMPER[:1] if alone else (args.setup,)), args.orifice)
    height = args.height if args.height is not None else (0.05 if alone else 0.14)
    if os.path.exists(args.out_dir):
        print(f"{PROG}: {args.out_dir} exists already; a bag is written to a new folder",
              file=sys.stderr)  # fmt: skip
        return 1
    started = time.monotonic()
    print(f"{PROG}: simulating {args.trials} {args.mode} drops of {args.setup} ...", flush=True)
    if alone:
        campaign = simulate_damper_campaign(
            None, args.trials, height, seed=args.seed, config=config, orifice=args.orifice,
            mass_kg=args.mass,
        )  # fmt: skip
    else:
        campaign = simulate_campaign(
            args.setup,
            args.mode,
            args.trials,
            height,
            mass_kg=args.mass,
            seed=args.seed,
            config=config,
            orifice=args.orifice,
        )
    t0 = time.time() if args.start is None else args.start
    try:
        summary = write_bag(
            campaign, args.out_dir, args.storage, t0=t0, dashboard_rate_hz=dashboard_rate_hz
        )
    except BagError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1
    if args.truth:
        tmp = f"{args.truth}.tmp"
        try:  # whole or not at all
            with open(tmp, "w") as f:
                json.dump([d.to_dict() for d in campaign.drops], f, indent=1)
            os.replace(tmp, args.truth)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            print(f"{PROG}: cannot write {args.truth}: {exc.strerror}", file=sys.stderr)
            return 1
    total = sum(summary.messages.values())
    print(
        f"{PROG}: wrote {summary.path} ({summary.storage}): {total} messages,"
        f" {campaign.duration_s:.2f} s of data, in {time.monotonic() - started:.1f} s"
    )
    for topic, count in summary.messages.items():
        print(f"  {topic}: {count}")
    return 0


def _identify(args: argparse.Namespace) -> int:
    from legdrop_sim import identify
    from legdrop_sim.config import merged

    params = merged(load_parameter_file(args.params_file) if args.params_file else {})
    if not args.check:
        started = time.monotonic()

        def progress(line: str) -> None:
            if args.verbose or not line.startswith(" "):
                print(f"{PROG}: {time.monotonic() - started:6.0f} s {line.strip()}", flush=True)

        params = identify.identify(params, progress)
    rows = identify.residuals(config_from_parameters(params))
    if args.json:
        print(json.dumps({
            "parameters": {k: params[k] for k in identify.identified_keys()},
            "targets": [
                {"key": r.target.key, "label": r.target.label, "unit": r.target.unit,
                 "paper": r.target.paper, "model": r.model, "residual": r.residual,
                 "tolerance": r.target.scale, "fitted": r.target.fitted,
                 "source": r.target.source}
                for r in rows
            ],
        }, indent=1))  # fmt: skip
    else:
        if not args.check:
            for key in identify.identified_keys():
                print(f"  {key:42} {params[key]:<10.4g} {identify.provenance(key)}")
            print()
        print(identify.format_residuals(rows))
    if args.out:
        try:
            with open(args.out, "w") as f:
                f.write(identify.parameter_file(params))
        except OSError as exc:
            print(f"{PROG}: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
            return 1
        if not args.json:
            print(f"{PROG}: wrote {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from legdrop_sim.campaign import CampaignError
    from legdrop_sim.damper_drop import DamperDropError
    from legdrop_sim.measurements import MeasurementError

    try:
        args = _parser().parse_args(argv)
        command = {
            "drop": _drop, "calibrate": _calibrate, "table": _table, "bag": _bag,
            "identify": _identify,
        }  # fmt: skip
        return command[args.command](args)
    except UsageError as exc:
        print(f"{PROG}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except (
        DropError,
        CalibrationError,
        LegError,
        CampaignError,
        SimConfigError,
        DamperDropError,
        MeasurementError,
    ) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
