"""``droneshow verify SHOWDIR``: a show's figures and every breach of the limits, drone by drone and moment by moment."""

from __future__ import annotations

import json
from dataclasses import asdict

from planner.breaches import find_breaches
from planner.limits import Limits
from planner.show import load_show
from planner.verify import verify_plan

SHOWN_FIGURES = ("drones", "duration_s", "max_speed_mps", "max_accel_mps2", "max_jerk_mps3", "min_separation_m", "min_separation_pair", "min_separation_time_s")


def verify_showdir(directory, limits: Limits, as_json: bool) -> int:
    """Print the show's figures and breaches; 0 if there are none, else 1."""
    show = load_show(directory)
    report = verify_plan(show.positions, show.dt, show.takeoff, show.positions[-1], limits, path_ratio=False)
    breaches = find_breaches(show.positions, show.dt, limits)
    if as_json:
        figures = {key: report.figures[key] for key in SHOWN_FIGURES}
        print(json.dumps({"ok": not breaches, "figures": figures, "breaches": [asdict(b) for b in breaches]}, indent=2, default=float))
        return 0 if not breaches else 1
    width = max(len(key) for key in SHOWN_FIGURES)
    for key in SHOWN_FIGURES:
        value = report.figures[key]
        print(f"{key:<{width}}  {value:.3f}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    if not breaches:
        print("verdict".ljust(width) + "  OK")
        return 0
    per_limit = {}
    for breach in breaches:
        per_limit.setdefault(breach.limit, set()).update(breach.drones)
    summary = ", ".join(
        f"{name} {sum(b.limit == name for b in breaches)} times ({len(drones)} drones)" for name, drones in per_limit.items()
    )
    print("verdict".ljust(width) + f"  {len(breaches)} breach(es): {summary}")
    for breach in breaches:
        print(f"  {breach.line()}")
    return 1


