"""How close two airborne drones came before, during and after a whole-show pause (or hold), from a rehearsal's truth.

    droneshow rehearse --no-ui --no-stdin --drones 100 --truth t.npz --faults config/faults/rtk-loss-one-drone.yaml
    python benchmarks/pause_separation.py t.npz [more.npz ...]

For each ground-truth record (``sitl.recorder`` npz: positions (k, n, 3), stages (k, n), gps_time_s (k,))
it prints the time from the first drone in HOLD to all in HOLD, and the smallest distance between two
drones higher than 0.5 m: before the first HOLD, from it to the first landing after it, and from there on.
"""

from __future__ import annotations

import argparse

import numpy as np

from fleet.stage import ShowStage
from gcs.flown import closest_pairs



def phases(stages: np.ndarray) -> tuple[int, int, int]:
    """Frame indices: the first HOLD, all in HOLD, the first LANDING or LANDED after the first HOLD (len when never)."""
    steps = len(stages)
    any_hold = np.flatnonzero((stages == ShowStage.HOLD).any(axis=1))
    first = int(any_hold[0]) if any_hold.size else steps
    every = np.flatnonzero((stages == ShowStage.HOLD).all(axis=1))
    down = np.flatnonzero(np.isin(stages, (ShowStage.LANDING, ShowStage.LANDED)).any(axis=1) & (np.arange(steps) > first))
    return first, int(every[0]) if every.size else steps, int(down[0]) if down.size else steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("truth", nargs="+", help="ground-truth npz files (rehearse --truth)")
    for path in parser.parse_args().truth:
        record = np.load(path)
        positions, stages, t = record["positions"].astype(np.float64), record["stages"], record["gps_time_s"]
        distances, pairs = closest_pairs(positions)
        first, every, down = phases(stages)

        def smallest(a: int, b: int) -> str:
            if b <= a or not np.isfinite(distances[a:b]).any():
                return "-"
            k = a + int(np.argmin(distances[a:b]))
            return f"{distances[k]:.2f} m (drones {pairs[k]}, {t[k] - t[0]:.1f} s into the record)"

        spread = f"{t[every] - t[first]:.3f} s" if every < len(t) else "never all"
        print(f"{path}\n  first HOLD to all HOLD: {spread}\n  before: {smallest(0, first)}\n"
              f"  paused or held: {smallest(first, down)}\n  landing from it: {smallest(down, len(t))}")


if __name__ == "__main__":
    main()
