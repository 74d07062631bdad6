"""``droneshow plan START.csv END.csv -o PLAN.npz``: plan one transition, verify it, write it only if it passes."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from planner.config import ASSIGNMENTS, METHODS, load_planner_config
from planner.errors import InputError
from planner.formations import check_same_size, check_separation, load_formation
from planner.transition import plan_transition
from planner.verify import verify_plan


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("start", help="start formation CSV (x,y,z[,r,g,b], metres ENU)")
    parser.add_argument("end", help="end formation CSV")
    parser.add_argument("-o", "--output", required=True, help="PLAN.npz to write (positions, dt, assignment)")
    parser.add_argument("--method", choices=METHODS, help="planning method (default: from the config)")
    parser.add_argument("--assignment", choices=ASSIGNMENTS, help="initial drone-to-target assignment")
    parser.add_argument("--config", help="planner YAML (default: the shipped config/planner.yaml)")
    parser.add_argument("--allow-violations", action="store_true",
                        help="write the plan even if it breaks a limit (to study the paper's method)")


def run(args: argparse.Namespace) -> int:
    output = Path(args.output)
    if not output.parent.is_dir():
        raise InputError(f"{output}: the folder {output.parent} does not exist")
    config = load_planner_config(args.config)
    config = replace(config, method=args.method or config.method, assignment=args.assignment or config.assignment)
    start, end = load_formation(args.start), load_formation(args.end)
    check_same_size(start.points, end.points, args.start, args.end)
    check_separation(start.points, config.limits.min_separation_m, args.start)
    check_separation(end.points, config.limits.min_separation_m, args.end)
    plan = plan_transition(start.points, end.points, config)
    # the path ratio (an exact min-sum assignment, slow at thousands of drones) is left to droneshow verify;
    # scheduled-lines hands over the verification it already passed
    report = plan.stats.get("verify_report") or verify_plan(
        plan.positions, plan.dt, start.points, end.points, config.limits, path_ratio=False
    )
    for violation in report.violations:
        print(f"droneshow plan: violation: {violation}", file=sys.stderr)
    figures = report.figures
    summary = (f"{config.method}: {figures['drones']} drones, {figures['duration_s']:.2f} s "
               f"({figures['duration_over_bound']:.2f}x the bound), min separation {figures['min_separation_m']:.2f} m, "
               f"max speed {figures['max_speed_mps']:.2f} m/s, max accel {figures['max_accel_mps2']:.2f} m/s^2, "
               f"{plan.stats.get('iterations', '-')} iterations, {plan.stats.get('exchanges', '-')} exchanges, "
               f"{plan.stats.get('wall_time_s', 0.0):.2f} s to plan")
    if not report.ok and not args.allow_violations:
        print(f"droneshow plan: {len(report.violations)} limit(s) broken; {args.output} not written "
              "(use --allow-violations to write it anyway)", file=sys.stderr)
        print(summary)
        return 1
    with output.open("wb") as handle:  # a file object, so that numpy does not append ".npz" to the name
        plan.save_npz(handle)
    print(summary)
    print(f"wrote {args.output}" + ("" if report.ok else " despite the violations above"))
    return 0
