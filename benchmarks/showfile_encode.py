"""Show-file encoding time: the demo show's per-drone files fitted and encoded (gcs.assets.assets_from_plan).

    python benchmarks/showfile_encode.py [--drones 100,500] [--runs 3]

``droneshow fly``, ``rehearse`` and ``reattach`` encode every slot's file before they upload (or,
for reattach, before they can map drones by the CRC of the file each holds). The plan is made
first and not timed; the table gives the encoding wall time per run, per drone, and the total size.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from config import config_path  # noqa: E402
from gcs.assets import assets_from_plan  # noqa: E402
from planner.show import plan_show  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", default="100")
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    print(f"{'drones':>6} {'runs':>4} {'encode s (min / max)':>22} {'ms per drone':>13} {'kB total':>9}")
    for n in (int(d) for d in args.drones.split(",")):
        plan = plan_show(config_path("shows", "demo.yaml"), n)
        times, assets = [], None
        for _ in range(args.runs):
            began = time.perf_counter()
            assets = assets_from_plan(plan)
            times.append(time.perf_counter() - began)
        size_kb = sum(len(f) for f in assets.files) / 1000
        print(f"{n:6} {args.runs:4} {min(times):10.2f} / {max(times):<9.2f} {1000 * min(times) / n:13.1f} {size_kb:9.1f}", flush=True)


if __name__ == "__main__":
    main()
