"""The whole `droneshow plan` command on benchmarks/planner.py's cases: wall time, user CPU, peak memory.

    python benchmarks/plan_command.py [--sizes 500,2000,5000] [--cases torus,...] [--keep DIR]

Each case's start and end formations are written as CSVs, then `droneshow plan START END -o
PLAN.npz` runs in its own process, start-up, reading, planning, verification and writing
included, as a user would run it (the targets: 500 drones <= 2 s, 2,000 <= 10 s, 5,000
<= 45 s and 4 GB). Run it on an idle machine: the figures are wall-clock.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.planner import cases  # noqa: E402

TARGET_S = {500: 2.0, 2000: 10.0, 5000: 45.0}
TIMEOUT_S = 900.0


def write_formation(path: Path, points: np.ndarray) -> None:
    np.savetxt(path, points, delimiter=",", header="x,y,z", comments="", fmt="%.6f")


def time_plan(start_csv: Path, end_csv: Path, plan_npz: Path) -> dict:
    """Run `droneshow plan` once: its wall time, its own user CPU and peak RSS, exit code, and T/bound as printed."""
    began = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-m", "gcs.cli", "plan", str(start_csv), str(end_csv), "-o", str(plan_npz)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watchdog = threading.Timer(TIMEOUT_S, process.kill)  # a bounded wait: a hung plan is killed
    watchdog.start()
    _, status, usage = os.wait4(process.pid, 0)  # the output is a few lines: it fits the pipe
    watchdog.cancel()
    wall_s = time.perf_counter() - began
    output = process.stdout.read()
    process.stdout.close()
    ratio = re.search(r"\(([0-9.]+)x the bound\)", output)
    return {"wall_s": wall_s, "user_s": usage.ru_utime, "peak_gb": usage.ru_maxrss / 1e6,  # ru_maxrss: kB on Linux
            "exit": os.waitstatus_to_exitcode(status), "over_bound": float(ratio.group(1)) if ratio else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="500,2000,5000")
    parser.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    parser.add_argument("--keep", type=Path, help="write the CSVs and plans here (default: a temporary folder)")
    args = parser.parse_args(argv)
    wanted = args.cases.split(",") if args.cases else None
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        print(f"{'case':24s} {'n':>5s} {'wall s':>8s} {'user s':>8s} {'peak GB':>8s} {'T/bound':>8s} {'target s':>8s}  exit")
        for n in [int(s) for s in args.sizes.split(",") if s]:
            for case, (start, end) in cases(n).items():
                if wanted and case not in wanted:
                    continue
                tag = f"{case.replace(' ', '_').replace('->', '_to_')}_{n}"
                start_csv, end_csv = folder / f"{tag}_start.csv", folder / f"{tag}_end.csv"
                write_formation(start_csv, start)
                write_formation(end_csv, end)
                result = time_plan(start_csv, end_csv, folder / f"{tag}.npz")
                ratio = "-" if result["over_bound"] is None else f"{result['over_bound']:.2f}"
                target = TARGET_S.get(n)
                print(f"{case:24s} {n:5d} {result['wall_s']:8.2f} {result['user_s']:8.2f} {result['peak_gb']:8.2f} {ratio:>8s} "
                      f"{'-' if target is None else f'{target:.0f}':>8s}  {result['exit']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
