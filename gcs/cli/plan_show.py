"""``droneshow plan-show SHOW.yaml -o SHOWDIR/ [--drones N]``: plan, verify and write a whole show."""

from __future__ import annotations

import argparse
import time

from config import config_path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", nargs="?", default=None, help="show YAML (default: the embedded config/shows/demo.yaml)")
    parser.add_argument("-o", "--output", required=True, help="SHOWDIR to write (created if missing)")
    parser.add_argument("--drones", type=int, default=None, help="number of drones (regenerates generated formations)")
    parser.add_argument("--config", default=None, help="planner YAML (default: config/planner.yaml)")


def run(args: argparse.Namespace) -> int:
    from planner.config import load_planner_config
    from planner.show import plan_show, save_show

    began = time.perf_counter()
    config = load_planner_config(args.config) if args.config else None
    show = plan_show(args.show or config_path("shows", "demo.yaml"), n_drones=args.drones, config=config)
    save_show(args.output, show)
    figures = show.report.get("figures", {})
    print(
        f"show {show.name!r} id {show.show_id:#010x}: {show.positions.shape[1]} drones, {show.duration_s:.1f} s, "
        f"verified ({len(show.report.get('violations', []))} violations), planned in {time.perf_counter() - began:.1f} s"
    )
    for name, t0, t1 in show.phases:
        print(f"  {t0:7.2f} - {t1:7.2f} s  {name}")
    if figures:
        print("  " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in figures.items() if not isinstance(v, (dict, list))))
    print(f"wrote {args.output}")
    return 0
