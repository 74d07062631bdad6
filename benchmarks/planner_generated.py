"""The whole `droneshow plan` command on generated formation pairs, with CAPT and the paper's APF on the same pairs.

    python benchmarks/planner_generated.py [--seeds B] [--sizes 500,2000,5000] [--pairs 30,10,3]
                                           [--baselines CAPT,paper] [--paper-pairs N] [--json benchmarks/results/planner_generated.json]
    python benchmarks/planner_generated.py --summary RUN1.json [RUN2.json ...] [--markdown]   # the tables of earlier runs

Pairs come from benchmarks/formation_pairs.py (seed set A is for tuning, B for reporting; the
defaults are B with 30 pairs at 500 drones, 10 at 2,000, 3 at 5,000, 2 at 10,000 and 1 at 16,000).
Every method runs in its own process on CSVs written for it: scheduled-lines as the user runs it
(`python -m gcs.cli plan START END -o PLAN.npz`: start-up, reading, planning, verification,
writing), a baseline through this script's ``--baseline`` mode. Wall time, CPU time (user +
system: on a shared machine the wall time includes waiting for a core) and peak RSS are the child's. Every plan that is written is then judged here by planner.verify.verify_plan (limits held:
continuous separation, speed, acceleration, jerk, arrival at rest one-to-one). "bound" is the
bottleneck leg flown rest to rest on the jerk-limited profile; "min-sum" the exact min-sum
assignment's total length (dense; skipped above 5,000 drones). For each size and method the
table gives worst, median and 90th percentile over the pairs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.formation_pairs import SEED_SETS, formation_pair  # noqa: E402
from planner.assignment import bottleneck_matching, reduced_assignment  # noqa: E402
from planner.limits import Limits  # noqa: E402
from planner.profiles import rest_to_rest_time  # noqa: E402
from planner.verify import verify_plan  # noqa: E402

PAIRS_PER_SIZE = {500: 30, 2000: 10, 5000: 3, 10000: 2, 16000: 1}
TARGET_WALL_S = {500: 2.0, 2000: 10.0, 5000: 45.0, 10000: 120.0, 16000: 300.0}
MIN_SUM_MAX_DRONES = 5000  # the exact dense min-sum needs n^2 doubles (2 GB at 16,000)
PAPER_MAX_DRONES = 5000  # the paper's APF at 10,000 drones runs for many minutes per pair
TIMEOUT_S = 1800.0
LIMITS = Limits()
DT_S = 0.04


def write_formation(path: Path, points: np.ndarray) -> None:
    np.savetxt(path, points, delimiter=",", header="x,y,z", comments="", fmt="%.6f")


def run_child(command: list[str]) -> dict:
    """Run one planning process: wall time, its peak RSS (GB), exit code and output."""
    began = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watchdog = threading.Timer(TIMEOUT_S, process.kill)  # a bounded wait: a hung plan is killed
    watchdog.start()
    output = process.stdout.read()
    _, status, usage = os.wait4(process.pid, 0)
    watchdog.cancel()
    process.stdout.close()
    return {"wall_s": time.perf_counter() - began, "user_s": usage.ru_utime + usage.ru_stime,
            "peak_gb": usage.ru_maxrss / 1e6,  # ru_maxrss: kB on Linux
            "exit": os.waitstatus_to_exitcode(status), "output": output.strip()}


def references(start: np.ndarray, end: np.ndarray) -> tuple[float, float | None]:
    """(the duration bound in s, the exact min-sum total in m or None above MIN_SUM_MAX_DRONES)."""
    distances = cdist(start, end)
    _, bottleneck_m = bottleneck_matching(distances)
    bound_s = float(rest_to_rest_time(bottleneck_m, LIMITS.vmax_mps, LIMITS.amax_mps2, LIMITS.jmax_mps3))
    if len(start) > MIN_SUM_MAX_DRONES:
        return bound_s, None
    targets = reduced_assignment(distances)
    return bound_s, float(np.linalg.norm(end[targets] - start, axis=1).sum())


def judge(plan_npz: Path, start, end, bound_s: float, min_sum_m: float | None) -> dict:
    """verify_plan's verdict and the ratios of one written plan."""
    with np.load(plan_npz) as data:
        positions, dt = data["positions"], float(data["dt"])
    report = verify_plan(positions, dt, start, end, LIMITS, path_ratio=False)
    figures = report.figures
    return {"limits_held": report.ok, "violations": report.violations[:2],
            "duration_over_bound": figures["duration_s"] / bound_s,
            "path_over_min_sum": figures["path_length_m"] / min_sum_m if min_sum_m else None,
            "min_separation_m": figures["min_separation_m"]}


def plan_pair(method: str, start_csv: Path, end_csv: Path, plan_npz: Path) -> dict:
    if method == "scheduled-lines":
        command = [sys.executable, "-m", "gcs.cli", "plan", str(start_csv), str(end_csv), "-o", str(plan_npz)]
    else:
        command = [sys.executable, __file__, "--baseline", method, str(start_csv), str(end_csv), str(plan_npz)]
    return run_child(command)


def baseline_main(method: str, start_csv: str, end_csv: str, plan_npz: str) -> int:
    """Child mode: plan one pair with a baseline and write its .npz (judged by the parent)."""
    from dataclasses import replace

    from benchmarks.baselines.capt import plan_capt
    from planner.config import PlannerConfig
    from planner.errors import InputError
    from planner.formations import load_formation
    from planner.transition import plan_transition

    start, end = load_formation(start_csv).points, load_formation(end_csv).points
    try:
        if method == "CAPT":
            plan = plan_capt(start, end, LIMITS, DT_S)
        else:
            plan = plan_transition(start, end, replace(PlannerConfig(), method="paper"))
    except InputError as exc:
        print(f"{method}: {exc}")
        return 2
    with open(plan_npz, "wb") as handle:
        plan.save_npz(handle)
    return 0


def percentiles(values: list[float]) -> str:
    """'worst / median / p90' of values (worst is the largest)."""
    if not values:
        return "-"
    v = np.asarray(values, dtype=np.float64)
    return f"{v.max():.3f} / {np.median(v):.3f} / {np.percentile(v, 90):.3f}"


def summary_rows(results: list[dict]) -> list[list[str]]:
    rows = []
    for n in sorted({r["n"] for r in results}):
        for method in dict.fromkeys(r["method"] for r in results if r["n"] == n):
            rs = [r for r in results if r["n"] == n and r["method"] == method]
            planned = [r for r in rs if "limits_held" in r]
            held = sum(r["limits_held"] for r in planned)
            rows.append([
                str(n), method, f"{held}/{len(rs)}", f"{len(planned)}/{len(rs)}",
                percentiles([r["duration_over_bound"] for r in planned]),
                percentiles([r["path_over_min_sum"] for r in planned if r["path_over_min_sum"] is not None]),
                percentiles([r["wall_s"] for r in rs]),
                percentiles([r["user_s"] for r in rs]),
                percentiles([r["peak_gb"] for r in rs]),
            ])
    return rows


HEADER = ["n", "method", "limits held", "planned", "T/bound worst/med/p90", "path/min-sum worst/med/p90",
          "wall s worst/med/p90", "CPU s worst/med/p90", "peak GB worst/med/p90"]


def print_table(rows: list[list[str]], header: list[str], markdown: bool = False) -> None:
    """Aligned columns, or a Markdown table (``markdown``) to paste into docs/planner.md."""
    if markdown:
        for row in [header, ["---"] * len(header)] + rows:
            print("| " + " | ".join(row) + " |", flush=True)
        return
    widths = [max(len(r[k]) for r in rows + [header]) for k in range(len(header))]
    for row in [header] + rows:
        print(" | ".join(v.ljust(w) for v, w in zip(row, widths)), flush=True)


PAIR_HEADER = ["n", "seed", "pair", "limits held", "T/bound", "path/min-sum", "wall s", "CPU s", "peak GB"]


def pair_rows(results: list[dict], method: str = "scheduled-lines") -> list[list[str]]:
    """One row per pair planned by ``method``: its verdict and figures."""
    rows = []
    for r in (r for r in results if r["method"] == method):
        held = ("yes" if r["limits_held"] else "NO") if "limits_held" in r else "no plan"
        ratio = f"{r['duration_over_bound']:.3f}" if "duration_over_bound" in r else "-"
        path = f"{r['path_over_min_sum']:.3f}" if r.get("path_over_min_sum") else "-"
        rows.append([str(r["n"]), str(r["seed"]), r["pair"], held, ratio, path, f"{r['wall_s']:.1f}", f"{r['user_s']:.1f}",
                     f"{r['peak_gb']:.2f}"])
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", choices=sorted(SEED_SETS), default="B", help="seed set (A: tuning, B: reporting, C: held out)")
    parser.add_argument("--sizes", default="500,2000,5000")
    parser.add_argument("--pairs", default=None, help="pairs per size, comma-separated (default: 30 at 500, 10 at 2,000, "
                                                      "3 at 5,000, 2 at 10,000, 1 at 16,000)")
    parser.add_argument("--first", type=int, default=0, help="skip this many pairs of the seed set")
    parser.add_argument("--only", default=None, help="comma-separated pair numbers within the seed set (e.g. a family "
                                                     "of hard pairs): these instead of --first and --pairs")
    parser.add_argument("--baselines", default="CAPT,paper", help="comma-separated, '' for none")
    parser.add_argument("--paper-pairs", type=int, default=None,
                        help="run the paper's APF on only the first this many pairs of each size (its plans take longest)")
    parser.add_argument("--json", default=str(Path(__file__).parent / "results" / "planner_generated.json"))
    parser.add_argument("--keep", type=Path, help="write the CSVs and plans here (default: a temporary folder)")
    parser.add_argument("--baseline", nargs=4, metavar=("METHOD", "START", "END", "PLAN"), help=argparse.SUPPRESS)
    parser.add_argument("--summary", nargs="+", metavar="JSON", help="print the tables of earlier runs' JSON files and exit")
    parser.add_argument("--markdown", action="store_true", help="with --summary: Markdown tables, with one row per pair")
    args = parser.parse_args(argv)
    if args.summary:
        loaded = [json.loads(Path(path).read_text()) for path in args.summary]
        print_summary(",".join(sorted({d["seeds"] for d in loaded})), [r for d in loaded for r in d["results"]], args.markdown)
        return 0
    if args.baseline:
        return baseline_main(*args.baseline)
    sizes = [int(s) for s in args.sizes.split(",") if s]
    counts = [int(c) for c in args.pairs.split(",")] if args.pairs else [PAIRS_PER_SIZE.get(n, 1) for n in sizes]
    methods = ["scheduled-lines"] + [m for m in args.baselines.split(",") if m]
    results = []
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        for n, count in zip(sizes, counts):
            picked = [int(k) for k in args.only.split(",")] if args.only else range(args.first, args.first + count)
            for rank, k in enumerate(picked):
                seed = SEED_SETS[args.seeds] + k
                pair = formation_pair(n, seed)
                tag = f"{n}_{args.seeds}{k}"
                start_csv, end_csv = folder / f"{tag}_start.csv", folder / f"{tag}_end.csv"
                write_formation(start_csv, pair.start)
                write_formation(end_csv, pair.end)
                bound_s, min_sum_m = references(pair.start, pair.end)
                for method in methods:
                    if method == "paper" and (n > PAPER_MAX_DRONES or (args.paper_pairs is not None
                                                                       and rank >= args.paper_pairs)):
                        continue
                    plan_npz = folder / f"{tag}_{method}.npz"
                    run = plan_pair(method, start_csv, end_csv, plan_npz)
                    row = {"n": n, "seed": seed, "pair": pair.name, "method": method, "bound_s": bound_s,
                           "wall_s": run["wall_s"], "user_s": run["user_s"], "peak_gb": run["peak_gb"], "exit": run["exit"]}
                    if run["exit"] == 0 and plan_npz.exists():
                        row.update(judge(plan_npz, pair.start, pair.end, bound_s, min_sum_m))
                        plan_npz.unlink() if args.keep is None else None
                    else:
                        row["failed"] = run["output"].splitlines()[-1] if run["output"] else f"exit {run['exit']}"
                    results.append(row)
                    write_json(args.json, args.seeds, results)  # after every pair: a cut-short run keeps its figures
                    verdict = ("held" if row["limits_held"] else "BROKEN " + "; ".join(row["violations"])) \
                        if "limits_held" in row else f"no plan: {row['failed'][:150]}"
                    ratio = f"{row['duration_over_bound']:.3f}" if "duration_over_bound" in row else "-"
                    print(f"{n:6d} seed {seed:6d} {method:15s} T/bound {ratio:>6s} wall {row['wall_s']:7.2f} s CPU {row['user_s']:7.2f} s "
                          f"peak {row['peak_gb']:5.2f} GB  {verdict}  [{pair.name}]", file=sys.stderr, flush=True)
    print_summary(args.seeds, results)
    print(f"wrote {args.json}")
    return 0


def write_json(path: str, seeds: str, results: list[dict]) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps({"seeds": seeds, "results": results}, indent=1, default=float) + "\n")


def print_summary(seeds: str, results: list[dict], markdown: bool = False) -> None:
    print(f"\nseed set {seeds}; whole command per pair; worst / median / 90th percentile over the pairs")
    print_table(summary_rows(results), HEADER, markdown)
    over = [r for r in results if r["method"] == "scheduled-lines" and r["wall_s"] > TARGET_WALL_S.get(r["n"], math.inf)]
    ratio_over = [r for r in results if r["method"] == "scheduled-lines" and r.get("duration_over_bound", math.inf) > 1.15]
    print(("\n" if markdown else "") + f"scheduled-lines pairs over the wall-time target: {len(over)}; "
          f"over 1.15 x the bound (or no plan): {len(ratio_over)}")
    if markdown:
        print("\nscheduled-lines, pair by pair:\n")
        print_table(pair_rows(results), PAIR_HEADER, markdown)


if __name__ == "__main__":
    sys.exit(main())
