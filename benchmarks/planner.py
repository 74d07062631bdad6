"""Transition planners side by side: scheduled-lines (default), the paper's APF, CAPT and ORCA-3D.

    python benchmarks/planner.py [--sizes 100,500,2000,5000] [--cases sphere,helix,...]
                                 [--ablation-size 500 | --ablation-size 0] [--json benchmarks/results/planner.json]

Cases are generated formation pairs whose own spacing is 2.75-3.15 m (>= 1.1 x the 2.5 m
separation). Every plan is measured with one yardstick (planner.verify.verify_plan): continuous
separation, 3D speed, acceleration and jerk at 25 Hz, and arrival one-to-one on the targets at
rest. "bound" is the bottleneck assignment's longest leg flown rest to rest on the time-optimal
jerk-limited profile; "min-sum" is the total length of the min-sum assignment (exact, dense
Hungarian on a reduced matrix, planner.assignment.reduced_assignment: about 27 s at 5,000
drones). ORCA (a Python loop over agents) is skipped above 2,000 drones, where one case would
take many minutes.

``--update`` merges the rows measured in this run into the existing JSON (same case, size and
method replaced), so that the baselines, which do not change with scheduled-lines, need not be
re-run with it; the printed table is the merged one.

The ablation re-plans every case at one size with one ingredient of scheduled-lines removed.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.baselines.capt import plan_capt  # noqa: E402
from benchmarks.baselines.orca import plan_orca  # noqa: E402
from planner import formations as F  # noqa: E402
from planner.assignment import bottleneck_matching, reduced_assignment  # noqa: E402
from planner.config import PlannerConfig  # noqa: E402
from planner.errors import InputError  # noqa: E402
from planner.profiles import rest_to_rest_time  # noqa: E402
from planner.scheduled import build_scheduled_plan, plan_scheduled  # noqa: E402
from planner.verify import verify_plan  # noqa: E402

ORCA_MAX_DRONES = 2000
ABLATION = {
    "scheduled-lines (all)": {},
    "without departure delays": {"delays": False},
    "without the bottleneck cap": {"capped": False},
    "without ordering rules": {"ordering_rules": False},
    "with in-step stretching (off by default)": {"in_step": True},
    "without repair (late-first, exchange)": {"repair_rounds": 0},
    "without chain search": {"search_drones": 0, "search_drones_late": 0},
    "without jerk limit (trapezoids)": {"jerk_limited": False},
}


def torus(n: int, spacing_m: float, center) -> np.ndarray:
    """n points on rings around a torus (major radius 2.5 x minor), scaled to the spacing."""
    minor = max(6, round(math.sqrt(n / 2.5)))
    major = math.ceil(n / minor)
    k = np.arange(n)
    u = 2 * math.pi * (k // minor) / major
    v = 2 * math.pi * (k % minor) / minor + 0.5 * (k // minor)
    points = np.column_stack([(2.5 + np.cos(v)) * np.cos(u), (2.5 + np.cos(v)) * np.sin(u), np.sin(v)])
    nearest = cKDTree(points).query(points, 2)[0][:, 1].min()
    return (points - points.mean(axis=0)) * (spacing_m * (1 + 1e-9) / nearest) + np.asarray(center)


def vertical_wall(n: int, spacing_m: float, center) -> np.ndarray:
    """n points on a square grid in the vertical x-z plane."""
    side = math.ceil(math.sqrt(n))
    k = np.arange(n)
    points = np.column_stack([(k % side) * spacing_m, np.zeros(n), (k // side) * spacing_m])
    return points - points.mean(axis=0) + np.asarray(center)


def cases(n: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Named (start, end) formation pairs of n drones, metres ENU."""
    c = (0.0, 0.0, 40.0)
    return {
        "sphere": (F.cube_lattice(n, 3.0, center=c), F.sphere(n, 2.9, center=(5, 0, 45))),
        "helix": (F.sphere(n, 3.0, center=c), F.helix(n, 2.8, center=(0, 5, 40))),
        "lattice": (F.helix(n, 3.1, center=c), F.cube_lattice(n, 2.75, center=(0, 0, 45))),
        "torus": (F.cube_lattice(n, 2.9, center=c), torus(n, 2.8, center=(0, 0, 45))),
        "takeoff grid": (F.takeoff_grid(n, 3.0), F.sphere(n, 3.0, center=c)),
        "vertical wall": (F.sphere(n, 3.15, center=c), vertical_wall(n, 2.75, center=(0, 10, 45))),
        "sparse->dense lattice": (F.cube_lattice(n, 6.0, center=c), F.cube_lattice(n, 2.75, center=c)),
    }


def measure(plan, start, end, limits, bound_s: float, min_sum_m: float | None, wall_s: float) -> dict:
    """The benchmark's figures for one plan (validity per limit, ratios, wall time)."""
    fig = verify_plan(plan.positions, plan.dt, start, end, limits, path_ratio=False).figures
    arrived = fig["arrival_error_m"] <= 1e-6 and fig["targets_one_to_one"] and fig["final_speed_mps"] <= 1e-6
    path_m = fig["path_length_m"]
    duration = fig["duration_s"]
    return {
        "sep_ok": fig["min_separation_m"] >= limits.min_separation_m,
        "v_ok": fig["max_speed_mps"] <= limits.vmax_mps * (1 + 1e-9),
        "a_ok": fig["max_accel_mps2"] <= limits.amax_mps2 * (1 + 1e-9),
        "j_ok": limits.jmax_mps3 is None or fig["max_jerk_mps3"] <= limits.jmax_mps3 * (1 + 1e-9),
        "arrival_ok": bool(arrived),
        "min_separation_m": fig["min_separation_m"],
        "max_speed_mps": fig["max_speed_mps"],
        "max_accel_mps2": fig["max_accel_mps2"],
        "max_jerk_mps3": fig["max_jerk_mps3"],
        "duration_s": duration,
        "duration_over_bound": duration / bound_s if bound_s > 0 else math.inf,
        "path_over_min_sum": path_m / min_sum_m if min_sum_m else None,
        "wall_s": wall_s,
        "iterations": plan.stats.get("iterations"),
        "exchanges": plan.stats.get("exchanges"),
    }


def _paper_planner():
    try:
        from planner.transition import plan_transition
    except ImportError:
        return None
    return plan_transition


def run_method(method: str, start, end, config: PlannerConfig, bound_s, min_sum_m) -> dict:
    limits, dt = config.limits, config.dt_s
    began = time.perf_counter()
    try:
        if method == "scheduled-lines":
            plan = plan_scheduled(start, end, config)
        elif method.startswith("ablation:"):
            plan = build_scheduled_plan(start, end, replace(config, scheduled=ABLATION[method[9:]]))
        elif method == "paper":
            plan = _paper_planner()(start, end, replace(config, method="paper"))
        elif method == "CAPT":
            plan = plan_capt(start, end, limits, dt)
        elif method == "ORCA-3D":
            plan = plan_orca(start, end, limits, dt, max_time_s=4 * bound_s + 10)
        else:
            raise ValueError(method)
    except InputError as exc:
        return {"failed": str(exc), "wall_s": time.perf_counter() - began}
    except Exception as exc:  # a baseline still under construction must not stop the run
        if method == "scheduled-lines":
            raise
        return {"failed": f"{type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - began}
    return measure(plan, start, end, limits, bound_s, min_sum_m, time.perf_counter() - began)


def skip_reason(method: str, n: int) -> str | None:
    if method == "paper" and _paper_planner() is None:
        return "planner.transition (paper method) not present in this build"
    if method == "ORCA-3D" and n > ORCA_MAX_DRONES:
        return f"skipped above {ORCA_MAX_DRONES} drones: its per-agent Python loop takes many minutes per case"
    if method == "ORCA-3D":
        try:
            import rvo23d  # noqa: F401
        except ImportError:
            return "rvo23d (jt-pyrvo23d) not installed"
    return None


def references(start, end, limits) -> tuple[float, float]:
    """(the duration bound in s, the min-sum assignment's total length in m) of one case."""
    distances = cdist(start, end)
    _, bottleneck_m = bottleneck_matching(distances)
    bound_s = float(rest_to_rest_time(bottleneck_m, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3))
    targets = reduced_assignment(distances.copy())
    return bound_s, float(distances[np.arange(len(start)), targets].sum())


def _cell(result: dict) -> list[str]:
    if "failed" in result:
        return ["fail"] * 5 + ["-", "-", f"{result['wall_s']:.2f}", result["failed"][:70]]
    ok = ["ok" if result[k] else "NO" for k in ("sep_ok", "v_ok", "a_ok", "j_ok", "arrival_ok")]
    path = "n/a" if result["path_over_min_sum"] is None else f"{result['path_over_min_sum']:.3f}"
    extra = (
        f"sep {result['min_separation_m']:.2f} v {result['max_speed_mps']:.2f} a {result['max_accel_mps2']:.1f} "
        f"j {result['max_jerk_mps3']:.0f}"
    )
    if result.get("iterations"):
        extra += f" it {result['iterations']} ex {result['exchanges']}"
    return ok + [f"{result['duration_over_bound']:.3f}", path, f"{result['wall_s']:.2f}", extra]


def table_row(result: dict) -> list:
    """One printed row of the table for a result (or a skipped method) of benchmark JSON."""
    if "skipped" in result:
        return [result["case"], result["n"], result["method"]] + ["-"] * 8 + [result["skipped"]]
    return [result["case"], result["n"], result["method"]] + _cell(result)


METHODS_ORDER = ["scheduled-lines", "paper", "CAPT", "ORCA-3D"]


def merged(previous: list[dict], new: list[dict]) -> list[dict]:
    """previous rows with those of the same (case, n, method) replaced by new ones; sorted by size, case, method."""
    rows = {(r["n"], r["case"], r["method"]): r for r in previous + new}
    case_rank = {name: k for k, name in enumerate(cases(1))}
    method_rank = {name: k for k, name in enumerate(METHODS_ORDER)}
    return sorted(rows.values(), key=lambda r: (r["n"], case_rank.get(r["case"], len(case_rank)),
                                                method_rank.get(r["method"], len(method_rank))))


HEADER = ["case", "n", "method", "sep", "v", "a", "j", "arrive", "T/bound", "path/minsum", "wall s", "figures"]


def print_table(rows: list[list[str]]) -> None:
    widths = [max(len(str(r[k])) for r in rows + [HEADER]) for k in range(len(HEADER))]
    for row in [HEADER] + rows:
        print("  ".join(str(v).ljust(w) for v, w in zip(row, widths)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,500,2000,5000")
    parser.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    parser.add_argument("--methods", default=",".join(METHODS_ORDER))
    parser.add_argument("--ablation-size", type=int, default=500, help="drones for the ablation (0: none)")
    parser.add_argument("--json", default=str(Path(__file__).parent / "results" / "planner.json"))
    parser.add_argument("--update", action="store_true", help="merge this run's rows into the existing JSON")
    args = parser.parse_args(argv)
    config = PlannerConfig()
    wanted = args.cases.split(",") if args.cases else None
    results = []
    for n in [int(s) for s in args.sizes.split(",") if s]:
        for case, (start, end) in cases(n).items():
            if wanted and case not in wanted:
                continue
            bound_s, min_sum_m = references(start, end, config.limits)
            for method in args.methods.split(","):
                reason = skip_reason(method, n)
                if reason:
                    results.append({"case": case, "n": n, "method": method, "skipped": reason})
                    continue
                result = run_method(method, start, end, config, bound_s, min_sum_m)
                results.append({"case": case, "n": n, "method": method, "bound_s": bound_s, **result})
                print(" ".join(str(v) for v in table_row(results[-1])), file=sys.stderr, flush=True)
    previous = json.loads(Path(args.json).read_text()) if args.update and Path(args.json).exists() else None
    if previous:
        results = merged(previous["results"], results)
    print_table([table_row(r) for r in results])
    ablation = []
    if args.ablation_size:
        n = args.ablation_size
        print(f"\nAblation at {n} drones, all cases: what each ingredient of scheduled-lines changes")
        variants = [f"ablation:{name}" for name in ABLATION] + (["paper"] if skip_reason("paper", n) is None else [])
        pairs = {case: (start, end, *references(start, end, config.limits)) for case, (start, end) in cases(n).items()}
        for variant in variants:
            per_case = [run_method(variant, s, e, config, b, m) for s, e, b, m in pairs.values()]
            measured = [r for r in per_case if "failed" not in r]
            valid = sum(all(r[k] for k in ("sep_ok", "v_ok", "a_ok", "j_ok", "arrival_ok")) for r in measured)
            ratios = [r["duration_over_bound"] for r in measured]
            entry = {
                "variant": variant.removeprefix("ablation:"),
                "cases": len(per_case),
                "failed_to_plan": len(per_case) - len(measured),
                "valid": valid,
                "sep_held": sum(r["sep_ok"] for r in measured),
                "jerk_held": sum(r["j_ok"] for r in measured),
                "min_separation_m": min((r["min_separation_m"] for r in measured), default=None),
                "worst_duration_over_bound": max(ratios, default=None),
                "median_duration_over_bound": statistics.median(ratios) if ratios else None,
                "wall_s": sum(r["wall_s"] for r in per_case),
            }
            ablation.append(entry)
            print(
                f"  {entry['variant']:40s} valid {valid}/{len(per_case)} (planned {len(measured)}), "
                f"sep held {entry['sep_held']}, jerk held {entry['jerk_held']}, min sep {entry['min_separation_m'] or 0:.2f} m, "
                f"T/bound worst {entry['worst_duration_over_bound'] or 0:.3f} median {entry['median_duration_over_bound'] or 0:.3f}, "
                f"wall {entry['wall_s']:.1f} s"
            )
    if previous and not ablation:
        ablation = previous.get("ablation", [])
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"results": results, "ablation": ablation}, indent=1, default=float) + "\n")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
