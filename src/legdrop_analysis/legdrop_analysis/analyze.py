"""legdrop-analyze: drops and work loops of rosbag2 bags, offline.

    legdrop-analyze BAG [BAG ...] [--json] [--csv DIR] [--plots DIR]
                    [--preset default|study] [--encoder-span N] [--force-span N] ...

Reads mcap and sqlite3 bags with rosbags (no ROS runtime needed) and feeds
their batches to the same analyser the analysis node runs, so the figures are
the node's. Prints a table of the drops (one row per contact) and the
composition per setup; ``--json`` prints ``{"drops": [...], "composition":
[...], "errors": [...]}`` instead; ``--csv DIR`` writes drops.csv and
composition.csv; ``--plots DIR`` writes PNG figures.

Exit status: 0 when every bag was read whole, 1 when some input was bad (each
problem is one line on stderr; whatever could be analysed is still
reported), 2 for bad options.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

from legdrop_analysis.alignment import ALIGNMENT_MODES
from legdrop_analysis.composition import SPRING_ONLY, SetupComposition, compose
from legdrop_analysis.filters import DEFAULT, PRESETS, FilterError, preset
from legdrop_analysis.offline import Report, analyze_bags
from legdrop_analysis.segmentation import AnalysisSettings, SettingsError
from legdrop_daq.cli import ArgumentParser, float_range, int_range
from legdrop_daq.contract import DROP_MODES

PROG = "legdrop-analyze"


def build_parser() -> argparse.ArgumentParser:
    defaults = AnalysisSettings()
    spans = ", ".join(f"{name} ({p.encoder}/{p.force})" for name, p in sorted(PRESETS.items()))
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bag folders or files")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.add_argument(
        "--csv", type=Path, metavar="DIR", help="write drops.csv and composition.csv there"
    )
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG figures there")
    p.add_argument(
        "--preset", default="default", choices=sorted(PRESETS),
        help=f"filter spans, encoder/force samples: {spans}",
    )  # fmt: skip
    p.add_argument(
        "--encoder-span", type=int_range(1, 100_001), metavar="N",
        help="encoder moving-average span, samples (default: the preset's)",
    )  # fmt: skip
    p.add_argument(
        "--force-span", type=int_range(1, 100_001), metavar="N",
        help="force moving-average span, samples (default: the preset's)",
    )  # fmt: skip
    p.add_argument(
        "--mass-kg", type=float_range(0.0, 100.0, low_open=True), metavar="KG",
        help=f"body mass when the bag has no condition (default: {defaults.mass_kg:g})",
    )  # fmt: skip
    p.add_argument(
        "--contact-threshold-n", type=float_range(0.0, 1e4), metavar="N",
        help="contact threshold, N; 0 = automatic (default: automatic)",
    )  # fmt: skip
    p.add_argument(
        "--encoder-internal-rate-hz", metavar="auto|HZ",
        help="the encoder's internal sample-and-hold: auto (found in the data), a rate in"
        " Hz (forced) or 0 (none) (default: auto)",
    )  # fmt: skip
    p.add_argument(
        "--force-alignment", choices=ALIGNMENT_MODES, default=defaults.force_alignment,
        help="force stamps against position: none, fixed (by --force-lag-s) or fit (found"
        f" from the drops; docs/analysis.md) (default: {defaults.force_alignment})",
    )  # fmt: skip
    p.add_argument(
        "--force-lag-s", type=float_range(-1.0, 1.0), default=0.0, metavar="S",
        help="lag of the force stamps, s: with fixed, the lag; with fit, the lag until a"
        " contact is fitted (default: 0)",
    )  # fmt: skip
    p.add_argument(
        "--include-flagged", action="store_true",
        help="take drops with lost, flagged or out-of-order samples into the composition"
        " and plots (default: left out)",
    )  # fmt: skip
    p.add_argument(
        "--setup", default="", help="setup label for every drop (default: the condition's)"
    )
    p.add_argument(
        "--orifice", default="", help="orifice for every drop (default: the condition's)"
    )
    p.add_argument(
        "--mode", default="", choices=DROP_MODES,
        help="free or slow for every drop (default: from the touch-down speed)",
    )  # fmt: skip
    p.add_argument(
        "--spring-only-setup", default=SPRING_ONLY, help="setup whose drops give E_impact"
    )
    p.add_argument(
        "--damper-setup",
        action="append",
        default=[],
        metavar="SETUP",
        help="setup of isolated damper drops (force against speed); repeatable (default: none)",
    )
    bar = p.add_mutually_exclusive_group()
    bar.add_argument(
        "--progress", action="store_true", default=None,
        help="a progress bar on stderr (default: when stderr is a terminal)",
    )  # fmt: skip
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="no bar")
    return p


def settings_from(args: argparse.Namespace) -> AnalysisSettings:
    spans = preset(args.preset) if args.preset else DEFAULT
    values: dict[str, Any] = {
        "encoder_span": args.encoder_span if args.encoder_span is not None else spans.encoder,
        "force_span": args.force_span if args.force_span is not None else spans.force,
        "setup": args.setup,
        "orifice": args.orifice,
        "mode": args.mode,
        "force_alignment": args.force_alignment,
        "force_lag_s": args.force_lag_s,
        "damper_setups": tuple(args.damper_setup or ()),
        "include_flagged": bool(args.include_flagged),
    }
    if args.mass_kg is not None:
        values["mass_kg"] = args.mass_kg
    if args.contact_threshold_n is not None:
        values["contact_threshold_n"] = args.contact_threshold_n
    if args.encoder_internal_rate_hz is not None:
        values["encoder_internal_rate_hz"] = args.encoder_internal_rate_hz
    return replace(AnalysisSettings(), **values)


class ProgressBar:
    """A one-line progress bar on stderr, redrawn at most 5 times a second."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self._last = 0.0
        self._shown = False

    def __call__(self, bag: str, fraction: float, seconds: float) -> None:
        now = time.monotonic()
        if fraction < 1.0 and now - self._last < 0.2:
            return
        self._last = now
        width = 30
        filled = round(width * min(max(fraction, 0.0), 1.0))
        name = bag if len(bag) <= 40 else "..." + bag[-37:]
        self.stream.write(
            f"\r{name} [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:5.1f} %"
            f"  {seconds:8.1f} s of data"
        )
        self._shown = True
        if fraction >= 1.0:
            self.stream.write("\n")
            self._shown = False
        self.stream.flush()


def _fmt(value: Any, scale: float = 1.0, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value * scale:.{digits}f}"


DROP_COLUMNS = (
    ("drop", lambda d: str(d["index"])),
    ("bnc", lambda d: str(d["bounce"])),
    ("setup", lambda d: (d["setup"] or "-") + (f"/{d['orifice']}" if d["orifice"] else "")),
    ("mode", lambda d: d["mode"]),
    ("LO", lambda d: "yes" if d["lifted_off"] else "no"),
    ("E_eff mJ", lambda d: _fmt(d["e_effective_j"], 1e3, 2)),
    ("u mJ", lambda d: _fmt(d.get("e_effective_uncertainty_j"), 1e3, 2)),
    ("E_load mJ", lambda d: _fmt(d["e_loading_j"], 1e3, 2)),
    ("E_ret mJ", lambda d: _fmt(d["e_return_j"], 1e3, 2)),
    ("c_max mm", lambda d: _fmt(d["max_compression_m"], 1e3, 2)),
    ("F_pk N", lambda d: _fmt(d["peak_force_n"], 1, 1)),
    ("F_pk BW", lambda d: _fmt(d["peak_force_bw"], 1, 2)),
    ("t_c ms", lambda d: _fmt(d["contact_time_s"], 1e3, 1)),
    ("v_TD m/s", lambda d: _fmt(d["touch_down_speed_mps"], 1, 3)),
    ("", lambda d: "" if d["level"] == "OK" else f"WARN: {d['message']}"),
)


def _table(headers: Sequence[str], rows: list[list[str]]) -> str:
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(headers)]
    lines = ["  ".join(h.rjust(w) if w else h for h, w in zip(headers, widths, strict=True))]
    for row in rows:
        lines.append(
            "  ".join(
                (c.rjust(w) if i < len(widths) - 1 else c)
                for i, (c, w) in enumerate(zip(row, widths, strict=True))
            ).rstrip()
        )
    return "\n".join(lines)


def drops_table(drops: list[dict[str, Any]]) -> str:
    headers = [name for name, _ in DROP_COLUMNS]
    rows = [[fn(d) for _, fn in DROP_COLUMNS] for d in drops]
    return _table(headers, rows)


def composition_table(rows: list[SetupComposition]) -> str:
    def stat(s: Any) -> str:
        if s.mean is None:
            return "-"
        return f"{s.mean * 1e3:.1f} ± {s.std * 1e3:.1f} ({s.n})"

    headers = [
        "setup",
        "orifice",
        "E_effective mJ",
        "E_cfriction mJ",
        "E_impact mJ",
        "E_viscous mJ",
    ]
    body = [
        [
            r.setup or "-",
            r.orifice or "-",
            stat(r.e_effective),
            stat(r.e_cfriction),
            stat(r.e_impact),
            stat(r.e_viscous),
        ]
        for r in rows
    ]
    text = _table(headers, body)
    notes = [f"  {r.setup}: {w}" for r in rows for w in r.warnings]
    notes += [f"  {r.setup}: left out, {why}" for r in rows for why in r.left_out]
    return text + ("\n" + "\n".join(notes) if notes else "")


def write_csv(folder: Path, drops: list[dict[str, Any]], composition: list[dict[str, Any]]) -> None:
    """drops.csv and composition.csv in ``folder``: the columns are every key
    any row has (in the order they first come); each file is written whole
    or not at all (a temporary file renamed)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, rows in (("drops.csv", drops), ("composition.csv", composition)):
        keys = list(dict.fromkeys(k for row in rows for k in row))
        tmp = folder / f".{name}.tmp"
        try:
            with open(tmp, "w", newline="") as handle:
                if keys:
                    writer = csv.DictWriter(handle, fieldnames=keys, restval="")
                    writer.writeheader()
                    for row in rows:
                        writer.writerow({k: csv_cell(v) for k, v in row.items()})
            tmp.replace(folder / name)
        finally:
            tmp.unlink(missing_ok=True)


def csv_cell(value: Any) -> Any:
    """A CSV cell: booleans 1/0, a figure a drop does not have empty, lists
    joined with "; " (docs/analysis.md, "Drop records")."""
    if isinstance(value, bool):
        return 1 if value else 0
    if value is None:
        return ""
    if isinstance(value, list):
        return "; ".join(str(v) for v in value)
    return value


def run(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = settings_from(args)
    except (FilterError, SettingsError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    show_bar = args.progress if args.progress is not None else sys.stderr.isatty()
    bar = ProgressBar(sys.stderr) if show_bar else None
    report: Report = analyze_bags(
        args.bags, settings, damper_setups=args.damper_setup, progress=bar
    )
    drops = [d.as_dict() for d in report.drops]
    rows = compose(
        [d.result for d in report.drops],
        spring_only=args.spring_only_setup,
        include_flagged=settings.include_flagged,
        recordings=[f"{d.bag}{d.namespace}" for d in report.drops],
    )
    composition = [r.as_dict() for r in rows]
    out_errors = list(report.errors)
    if args.csv is not None:
        try:
            write_csv(args.csv, drops, composition)
        except OSError as exc:
            out_errors.append(f"cannot write the CSV files to {args.csv}: {exc}")
    if args.plots is not None:
        from legdrop_analysis.plots import write_plots

        try:
            for path in write_plots(args.plots, report.drops, rows, settings.include_flagged):
                print(f"{PROG}: wrote {path}", file=sys.stderr)
        except OSError as exc:
            out_errors.append(f"cannot write the plots to {args.plots}: {exc}")
    if args.json:
        json.dump(
            {"drops": drops, "composition": composition, "errors": out_errors},
            sys.stdout,
            indent=1,
            allow_nan=False,
            default=_json_default,
        )
        sys.stdout.write("\n")
    else:
        print(
            f"{len(drops)} contact(s) in {len(args.bags)} bag(s),"
            f" {report.samples} samples, {report.data_seconds:.1f} s of data"
        )
        if drops:
            print(drops_table(drops))
        print()
        print("composition per setup (mean ± std (n) over trials):")
        print(composition_table(rows))
    for note in report.notes:
        print(f"{PROG}: {note}", file=sys.stderr)
    for error in out_errors:
        print(f"{PROG}: {error}", file=sys.stderr)
    return 1 if out_errors else 0


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return run(argv)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
