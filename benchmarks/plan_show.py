"""Where `droneshow plan-show` spends its time on the embedded demo show, and the whole command's wall time.

    python benchmarks/plan_show.py [--sizes 100,500,1000] [--skip-parts]
    python benchmarks/plan_show.py --free-return 1000

The second form plans only the demo's free return to the takeoff grid at that size, once per set
of scheduled-lines options in FREE_RETURN_OPTIONS (plan-show uses every option), and prints each
one's CPU seconds and how long the return lasts: the options a quicker free return was judged by.

For each size, two measurements in the same run:
- parts (the baseline: everything in one process, one after another): the CPU seconds of each
  independent plan that plan-show hands to its executor (the free return to the takeoff grid,
  each transition, the staged return), of the rest of planning in the calling process (takeoff
  climb, reshuffle, whole-show verification) and of writing the SHOWDIR;
- the whole command `droneshow plan-show -o DIR --drones N` in its own process, as a user runs
  it (one local process per core): wall time, user CPU of it and its pool, peak memory;
and how long the free return and the whole show last.
The target is 1,000 drones <= 15 s. The figures are wall-clock and CPU time: say how loaded the machine was.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import Executor, Future
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from config import config_path  # noqa: E402
from planner import formations  # noqa: E402
from planner.config import load_planner_config  # noqa: E402
from planner.scheduled import plan_scheduled  # noqa: E402
from planner.show import plan_show, save_show  # noqa: E402

TIMEOUT_S = 1800.0
TARGET_S = {1000: 15.0}
PART_KEYS = ("free return", "transitions", "staged return", "in process", "writing")  # the parts plan-show runs
FREE_RETURN_OPTIONS = {
    "every option (plan-show)": {},
    "repair rounds, a quarter of the chain search": {"search_drones": 0, "search_drones_late": 500},
    "repair rounds, no chain search": {"search_drones": 0, "search_drones_late": 0},
    "one repair round, no chain search": {"repair_rounds": 1, "search_drones": 0, "search_drones_late": 0},
    "the chain search, no repair round": {"repair_rounds": 0},
    "no repair, no chain search (the landing's)": {"repair_rounds": 0, "search_drones": 0, "search_drones_late": 0},
}


class TimingExecutor(Executor):
    """Runs each submitted call at once in this process and records (function name, CPU seconds)."""

    def __init__(self):
        self.calls: list[tuple[str, float]] = []
        self.results: list = []

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        began = time.process_time()
        try:
            self.results.append(fn(*args, **kwargs))
            future.set_result(self.results[-1])
        except Exception as exc:  # the caller sees it from result(), as from any executor
            self.results.append(None)
            future.set_exception(exc)
        self.calls.append((fn.__name__, time.process_time() - began))
        return future


def parts(drones: int) -> dict[str, float]:
    """CPU seconds of each part of planning and writing the demo at ``drones``, in one process."""
    timing = TimingExecutor()
    began = time.process_time()
    show = plan_show(config_path("shows", "demo.yaml"), n_drones=drones, executor=timing)
    total = time.process_time() - began
    plans = [seconds for name, seconds in timing.calls if name == "plan_scheduled"]
    staged = sum(seconds for name, seconds in timing.calls if name == "staged_return")
    result = {"free return": plans[0], "transitions": sum(plans[1:]), "longest transition": max(plans[1:]),
              "staged return": staged, "in process": total - sum(plans) - staged}
    result["free return lasts"], result["show lasts"] = timing.results[0].duration_s, show.duration_s
    with tempfile.TemporaryDirectory() as tmp:
        began = time.process_time()
        save_show(tmp, show)
        result["writing"] = time.process_time() - began
    return result


def whole_command(drones: int) -> dict:
    """Run `droneshow plan-show` once: wall time, user CPU (with its pool), peak RSS of its largest process, exit code."""
    with tempfile.TemporaryDirectory() as tmp:
        began = time.perf_counter()
        process = subprocess.Popen([sys.executable, "-m", "gcs.cli", "plan-show", "-o", str(Path(tmp) / "show"),
                                    "--drones", str(drones)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        watchdog = threading.Timer(TIMEOUT_S, process.kill)  # a bounded wait: a hung run is killed
        watchdog.start()
        _, status, usage = os.wait4(process.pid, 0)
        watchdog.cancel()
        wall_s = time.perf_counter() - began
        process.stderr.close()
    # wait4's usage covers the command and the pool processes it waited for
    return {"wall_s": wall_s, "user_s": usage.ru_utime, "peak_gb": usage.ru_maxrss / 1e6,  # ru_maxrss: kB on Linux
            "exit": os.waitstatus_to_exitcode(status)}


def free_return_options(drones: int) -> None:
    """Plan the demo's free return (its cube into the takeoff grid 5 m up) with each of FREE_RETURN_OPTIONS."""
    cube = formations.cube_lattice(drones, 3.0, center=(0.0, 0.0, 22.0))
    air = formations.takeoff_grid(drones, 3.0) + np.array([0.0, 0.0, 5.0])
    config = load_planner_config(None)
    print("| free return planned with | CPU | return lasts |")
    print("|---|---|---|")
    for name, options in FREE_RETURN_OPTIONS.items():
        began = time.process_time()
        plan = plan_scheduled(cube, air, dataclasses.replace(config, scheduled={**config.scheduled, **options}))
        print(f"| {name} | {time.process_time() - began:.1f} s | {plan.duration_s:.2f} s |", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,500,1000")
    parser.add_argument("--skip-parts", action="store_true", help="time only the whole command")
    parser.add_argument("--free-return", type=int, metavar="N", help="only the free return at N drones, per option set")
    args = parser.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    if args.free_return:
        free_return_options(args.free_return)
        print(f"load average at end: {os.getloadavg()[0]:.1f}")
        return 0
    header = ["drones", "free return", "transitions (longest)", "staged return", "in process", "writing",
              "one process, sum", "plan-show wall", "user CPU", "peak memory", "target",
              "free return lasts", "show lasts"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for drones in (int(s) for s in args.sizes.split(",")):
        cpu = None if args.skip_parts else parts(drones)
        parts_s = sum(v for k, v in cpu.items() if k in PART_KEYS) if cpu else 0.0
        run = whole_command(drones)
        cells = [str(drones)]
        if cpu:
            cells += [f"{cpu['free return']:.1f} s", f"{cpu['transitions']:.1f} s ({cpu['longest transition']:.1f} s)",
                      f"{cpu['staged return']:.1f} s", f"{cpu['in process']:.1f} s", f"{cpu['writing']:.1f} s",
                      f"{parts_s:.1f} s"]
        else:
            cells += ["-"] * 6
        status = "" if run["exit"] == 0 else f" (exit {run['exit']})"
        target = TARGET_S.get(drones)
        cells += [f"{run['wall_s']:.1f} s{status}", f"{run['user_s']:.1f} s", f"{run['peak_gb']:.2f} GB",
                  f"<= {target:g} s" if target else "-"]
        cells += [f"{cpu['free return lasts']:.2f} s", f"{cpu['show lasts']:.2f} s"] if cpu else ["-", "-"]
        print("| " + " | ".join(cells) + " |", flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
