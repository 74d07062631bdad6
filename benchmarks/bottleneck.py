"""The bottleneck matching (planner.assignment.bottleneck_matching) against the same search settling one column at a time.

    python benchmarks/bottleneck.py [--sizes 2000,5000]

Both start from the same greedy matching within the lower bound and match each drone left over
along an augmenting path; the baseline is the search before (a Dijkstra over targets that settles
one column per step), the planner's settles every column within the bound so far in blocks and
stops at the first free one. Both are exact: the table gives each one's CPU time, the bottleneck
leg L* each found (they must be equal) and how many drones the greedy start left over. Pairs:
benchmarks/planner.py's cases, a sphere into a lattice (3 m) and the 1,000-drone demo's return to
the takeoff grid scaled to n (its cube into the grid 5 m up). CPU time: say how loaded the machine was.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.planner import cases  # noqa: E402
from planner import formations as F  # noqa: E402
from planner.assignment import _greedy_matching_under, bottleneck_lower_bound, bottleneck_matching  # noqa: E402


def one_column_at_a_time(distances: np.ndarray) -> float:
    """The baseline: L* from the greedy start and a plain minimax Dijkstra per drone left over."""
    lower = bottleneck_lower_bound(distances)
    match = _greedy_matching_under(distances, lower)
    owner = np.full(distances.shape[1], -1, dtype=np.int64)
    owner[match[match >= 0]] = np.flatnonzero(match >= 0)
    bottleneck_m = lower
    for free_row in np.flatnonzero(match < 0).tolist():
        label, parent = distances[free_row].copy(), np.full(len(owner), free_row, dtype=np.int64)
        settled = np.zeros(len(owner), dtype=bool)
        while True:
            column = int(np.argmin(np.where(settled, np.inf, label)))
            if owner[column] < 0:
                break
            settled[column] = True
            through = np.maximum(distances[owner[column]], label[column])
            better = (through < label) & ~settled
            label[better], parent[better] = through[better], owner[column]
        bottleneck_m = max(bottleneck_m, float(label[column]))
        while column >= 0:
            row = int(parent[column])
            match[row], owner[column], column = column, row, int(match[row])
    return bottleneck_m


def pairs(n: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    extra = {
        "sphere -> lattice 3 m": (F.sphere(n, 3.0, center=(0, 0, 40)), F.cube_lattice(n, 3.0, center=(0, 0, 45))),
        "demo return to grid": (F.cube_lattice(n, 3.0, center=(0, 0, 22)), F.takeoff_grid(n, 3.0) + [0.0, 0.0, 5.0]),
    }
    return {**cases(n), **extra}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="2000,5000")
    args = parser.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    print("| n | pair | left over by the greedy start | one column at a time (before) | in blocks (planner) | L* before / planner |")
    print("|---|---|---|---|---|---|")
    for n in (int(s) for s in args.sizes.split(",")):
        for name, (start, end) in pairs(n).items():
            distances = cdist(start, end)
            left = int((_greedy_matching_under(distances, bottleneck_lower_bound(distances)) < 0).sum())
            began = time.process_time()
            before_m = one_column_at_a_time(distances)
            before_s = time.process_time() - began
            began = time.process_time()
            ours_m = bottleneck_matching(distances)[1]
            ours_s = time.process_time() - began
            same = "equal" if ours_m == before_m else "DIFFER"
            print(f"| {n} | {name} | {left} | {before_s:.2f} s | {ours_s:.2f} s | {before_m:.3f} / {ours_m:.3f} m ({same}) |", flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
