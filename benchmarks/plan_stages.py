"""Where `plan_scheduled` spends its CPU time and memory at record scale, stage by stage.

    python benchmarks/plan_stages.py [--sizes 2000,5000,10000] [--pair sphere-lattice]

Plans a sphere (3 m) into a cubic lattice (3 m) 5 m above it (or --pair demo-return: the demo's
cube into the takeoff grid) with scheduled-lines in this process. Each stage's CPU seconds and
the peak resident memory of the process while it ran (VmRSS, sampled every 20 ms from /proc:
a short spike can be missed; the process peak VmHWM is exact) are printed as a table, then the
plan's T/bound. Run big sizes one at a time under a memory cap, e.g.
`nice -n 19 prlimit --as=14000000000 python benchmarks/plan_stages.py --sizes 10000`.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import planner.capped_assignment as capped  # noqa: E402
import planner.scheduled as scheduled  # noqa: E402
from planner import formations  # noqa: E402
from planner.config import load_planner_config  # noqa: E402

STAGES = [
    (capped, "cdist", "distances (n x n)"),
    (capped, "bottleneck_matching", "bottleneck matching"),
    (capped, "maximum_bipartite_matching", "Hopcroft-Karp (fallback graph)"),
    (capped, "_nearest_allowed", "nearest targets (sparse graph)"),
    (capped, "_min_cost_matching", "min-cost matching (OR-Tools)"),
    (capped, "improve_by_swaps", "swaps (sparse graph)"),
    (scheduled, "conflict_pairs", "conflict pairs"),
    (scheduled, "precedence_order", "ordering rules"),
    (scheduled, "schedule_departures", "departure schedules"),
    (scheduled, "chain_search", "chain search"),
    (scheduled, "verify_plan", "verification"),
]


def _status_gb(key: str) -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(key):
                return int(line.split()[1]) / 1e6
    return 0.0


class Stages:
    """Wraps each stage function: its CPU seconds, calls and the process's peak RSS while it ran."""

    def __init__(self):
        self.rows: dict[str, list] = {}
        self._peak = 0.0
        threading.Thread(target=self._sample, daemon=True).start()

    def _sample(self) -> None:
        while True:
            self._peak = max(self._peak, _status_gb("VmRSS"))
            time.sleep(0.02)

    def wrap(self, module, name: str, label: str) -> None:
        fn = getattr(module, name)

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            self._peak = _status_gb("VmRSS")
            began = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                row = self.rows.setdefault(label, [0.0, 0, 0.0])
                row[0] += time.process_time() - began
                row[1] += 1
                row[2] = max(row[2], self._peak)

        setattr(module, name, timed)


def pair(name: str, n: int):
    if name == "demo-return":
        return formations.cube_lattice(n, 3.0, center=(0, 0, 22)), formations.takeoff_grid(n, 3.0) + [0.0, 0.0, 5.0]
    return formations.sphere(n, 3.0, center=(0, 0, 40)), formations.cube_lattice(n, 3.0, center=(0, 0, 45))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="2000,5000")
    parser.add_argument("--pair", choices=("sphere-lattice", "demo-return"), default="sphere-lattice")
    args = parser.parse_args()
    stages = Stages()
    for module, name, label in STAGES:
        stages.wrap(module, name, label)
    print(f"load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    print("| n | stage | CPU | calls | peak RSS while it ran |")
    print("|---|---|---|---|---|")
    for n in (int(s) for s in args.sizes.split(",")):
        stages.rows.clear()
        start, end = pair(args.pair, n)
        began = time.process_time()
        plan = scheduled.plan_scheduled(start, end, load_planner_config(None))
        total = time.process_time() - began
        for label, (cpu, calls, peak) in stages.rows.items():
            print(f"| {n} | {label} | {cpu:.1f} s | {calls} | {peak:.2f} GB |")
        ratio = plan.stats["verify_report"].figures["duration_over_bound"]
        print(f"| {n} | whole plan_scheduled (T/bound {ratio:.3f}) | {total:.1f} s | 1 | {_status_gb('VmHWM'):.2f} GB (process peak) |",
              flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
