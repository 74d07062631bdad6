"""The capped assignment's solver: OR-Tools' cost-scaling assignment (the planner's) against scipy's
dense linear_sum_assignment on the reduced capped matrix (the planner's solver before OR-Tools').

    python benchmarks/assignment.py [--sizes 2000,5000] [--cases torus,...]

Both minimise sum (L / L*)^3 over the assignments with every leg within the bottleneck bound L*
(planner.capped_assignment); the table gives each solver's wall time on benchmarks/planner.py's
cases, their ratio, and whether the two found the same assignment (else the cost difference).
The OR-Tools time is the whole capped_assignment call (distances and bound included); the scipy
time is its solve alone, given the distances.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.planner import cases  # noqa: E402
from planner.assignment import bottleneck_lower_bound, reduced_assignment  # noqa: E402
from planner.capped_assignment import capped_assignment  # noqa: E402

EXPONENT = 3.0


def scipy_capped(distances: np.ndarray, cap_m: float) -> np.ndarray:
    """The earlier solver: disallowed legs cost 2n + 1, the matrix is row/column reduced, then dense Hungarian."""
    n = len(distances)
    cost = np.where(distances <= cap_m * (1 + 1e-12), (distances / cap_m) ** EXPONENT, 2.0 * n + 1.0)
    return reduced_assignment(cost)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="2000,5000")
    parser.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    args = parser.parse_args()
    wanted = args.cases.split(",") if args.cases else None
    header = f"{'case':22} {'n':>5} {'OR-Tools s':>10} {'scipy s':>9} {'ratio':>6}  same assignment"
    print(header)
    print("-" * len(header))
    for n in (int(s) for s in args.sizes.split(",")):
        for name, (start, end) in cases(n).items():
            if wanted and name not in wanted:
                continue
            began = time.perf_counter()
            ours, cap_m = capped_assignment(start, end, EXPONENT)
            ours_s = time.perf_counter() - began
            distances = cdist(start, end)
            if cap_m != bottleneck_lower_bound(distances):
                print(f"{name:22} {n:5}  (bottleneck above its lower bound: compared at the same cap)")
            began = time.perf_counter()
            theirs = scipy_capped(distances, cap_m)
            scipy_s = time.perf_counter() - began
            rows = np.arange(n)
            same = "yes" if np.array_equal(ours, theirs) else (
                f"no, cost {((distances[rows, ours] / cap_m) ** EXPONENT).sum() - ((distances[rows, theirs] / cap_m) ** EXPONENT).sum():+.2e}")
            print(f"{name:22} {n:5} {ours_s:10.2f} {scipy_s:9.2f} {scipy_s / ours_s:6.1f}  {same}", flush=True)


if __name__ == "__main__":
    main()
