"""``droneshow verify PLAN.npz --start START.csv --end END.csv`` or ``droneshow verify SHOWDIR``: check a plan or a
show, print its figures, exit 1 on any violation."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from planner.config import load_planner_config
from planner.errors import InputError
from planner.formations import load_formation
from planner.verify import verify_plan

PLAN_KEYS = ("positions", "dt", "assignment")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", help="PLAN.npz written by droneshow plan, or a SHOWDIR (every breach, per drone and moment)")
    parser.add_argument("--start", help="start formation CSV (required for a PLAN.npz)")
    parser.add_argument("--end", help="end formation CSV (required for a PLAN.npz)")
    parser.add_argument("--json", action="store_true", help="print the figures and violations as JSON")
    parser.add_argument("--plot", metavar="DIR", help="write PNG figures (paths, speed, acceleration, distance)")
    parser.add_argument("--config", help="planner YAML whose limits apply (default: the shipped one)")


def load_plan_arrays(path) -> tuple[np.ndarray, float]:
    """positions (steps, n, 3) and dt (s) from a PLAN.npz; InputError names the file and the missing key."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [key for key in PLAN_KEYS if key not in data.files]
            if missing:
                raise InputError(f"{path}: missing key '{missing[0]}' (a plan holds {', '.join(PLAN_KEYS)})")
            positions, dt = np.asarray(data["positions"], dtype=np.float64), float(data["dt"])
    except (OSError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{path}: not a readable .npz plan ({exc.__class__.__name__})") from None
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise InputError(f"{path}: positions must have shape (steps, n, 3), got {positions.shape}")
    return positions, dt


def _format_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, list):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    return str(value)


def run(args: argparse.Namespace) -> int:
    limits = load_planner_config(args.config).limits
    if Path(args.plan).is_dir():
        from gcs.cli.verify_show import verify_showdir

        return verify_showdir(args.plan, limits, args.json)
    if not (args.start and args.end):
        raise InputError(f"{args.plan}: a plan needs --start and --end (the formations it joins)")
    positions, dt = load_plan_arrays(args.plan)
    start, end = load_formation(args.start), load_formation(args.end)
    report = verify_plan(positions, dt, start.points, end.points, limits)
    if args.json:
        print(json.dumps({"ok": report.ok, "violations": report.violations, "figures": report.figures}, indent=2))
    else:
        width = max(len(key) for key in report.figures)
        for key, value in report.figures.items():
            print(f"{key:<{width}}  {_format_value(value)}")
        print("verdict".ljust(width) + ("  OK" if report.ok else f"  {len(report.violations)} violation(s)"))
        for violation in report.violations:
            print(f"  - {violation}")
    if args.plot:
        from planner.plots import write_plots

        for path in write_plots(args.plot, positions, dt, report.min_distance_m, limits):
            if not args.json:
                print(f"wrote {path}")
    return 0 if report.ok else 1
