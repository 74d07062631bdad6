"""`land` at random show instants: the stored landing, the landing planned when commanded and the vertical
one, from the simulator's truth.

    python -m benchmarks.landing [--drones 500] [--instants 10 | --show-times T ...] [--links clean lossy-wifi]
                                 [--seed 1] [--modes stored live vertical] [--showdir DIR] [--grid-s 0.5]
                                 [--grid-near-instants] [--save DIR]
    python -m benchmarks.landing --plan-only [--drones 500] [--instants 10]
    python -m benchmarks.landing --grid-only [--drones 100 500 1000] [--grid-s 0.5]

The demo is planned and its files encoded once for ``--drones`` (or read from ``--showdir``, a
``droneshow plan-show`` SHOWDIR, with its stored landings); without ``--showdir`` its landings are
planned here as plan-show plans them (``--grid-s`` apart). For each link (clean, or a config/faults file
such as lossy-wifi) and each of ``--instants`` show times drawn at random over the flight (takeoff,
transitions and holds, up to the planned ending), a rehearsal flies it (as ``droneshow rehearse``: the
simulator in its own process) and its operator is told ``land`` at that show time (a line on this
process's stdin, a pipe). From the truth record:
- the smallest distance between two airborne (> 0.5 m) drones from the command until all are down;
- how many landed, and how many distinct own takeoff spots (within 0.3 m) they landed on;
- command to first descent: the first truth sample at which a drone is 0.2 m lower than where it was
  when the first drone began the landing (stage LANDING: the activation instant) for a planned landing,
  or than where it was at the command (vertical).
"stored" is `land` on a show with stored landings (the pause rests on a grid point; each drone got its
landing bundle with the show, so only the activation goes out then), "live" `land` on the same show
without them (planned, fitted and encoded when commanded), "vertical" `land SLOT` for every slot, NAV_LAND
to each drone, flown in the same run. ``--grid-near-instants`` stores only the grid points that a land at
the instants can rest on (the same landing path at landing time, for a fraction of the planning);
``--save DIR`` writes the show and the landings stored here as a SHOWDIR, for ``--showdir DIR`` later.
``--plan-only`` times planner.landing alone; ``--grid-only`` times the stored landings' planning (what
plan-show adds), on a local pool of one process per core.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import re
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from config import config_path
from fleet.stage import ShowStage
from gcs.assets import assets_from_plan, show_plan_from, with_landings
from gcs.cli.rehearse import BUNDLED_CAPTURE, rehearse
from gcs.flown import closest_pairs
from gcs.landing_files import plan_stored_landings
from planner.config import load_planner_config
from planner.landing import formation_at, plan_landing
from planner.landing_grid import DEFAULT_GRID_S
from planner.show import plan_show, save_show

REPO = Path(__file__).resolve().parents[1]
DESCENT_M = 0.2
ON_SPOT_M = 0.3
MODES = ("stored", "live", "vertical")
SHOW_TIME = re.compile(r"\[show\] t=\s*(-?[0-9.]+) s")


class ShowTimeTap(logging.Handler):
    """The first monitor line with a show time >= 0: (show time s, monotonic s when logged)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: tuple[float, float] | None = None

    def emit(self, record: logging.LogRecord) -> None:
        match = SHOW_TIME.search(record.getMessage())
        if self.seen is None and match and float(match.group(1)) >= 0:
            self.seen = float(match.group(1)), time.monotonic()


async def fly_and_land(plan, assets, land_at_s: float, planned: bool, faults: Path | None, tmp: Path, stdin_w: int) -> dict:
    """One rehearsal of ``assets`` whose operator says ``land`` (``planned``) or ``land SLOT`` for every slot at
    show time ``land_at_s``; the truth figures."""
    truth_path = tmp / "truth.npz"
    tap = ShowTimeTap()
    logging.getLogger("droneshow.workflow").addHandler(tap)

    async def operator() -> float:
        while tap.seen is None:
            await asyncio.sleep(0.05)
        seen_s, seen_at = tap.seen
        await asyncio.sleep(max(0.0, land_at_s - seen_s - (time.monotonic() - seen_at)))
        commanded_s = seen_s + time.monotonic() - seen_at
        for line in ["land"] if planned else [f"land {slot}" for slot in range(len(assets.files))]:
            os.write(stdin_w, f"{line}\n".encode())
            await asyncio.sleep(0.002)  # the station reads one line per wakeup of its stdin reader
        return commanded_s

    command = asyncio.create_task(operator())
    try:
        report = await rehearse(plan, assets, faults, f"file:{BUNDLED_CAPTURE}", ui=False, stdin=True, log_path=tmp / "flight.jsonl",
                       keep_truth=truth_path)
    finally:
        logging.getLogger("droneshow.workflow").removeHandler(tap)
    commanded_s = command.result() if command.done() else float("nan")
    command.cancel()
    if not np.isfinite(commanded_s):  # nothing flew (e.g. a no-go at preflight): say so, measure nothing
        return {"min_sep_m": float("nan"), "landed": report.landed, "on_spot": 0, "first_descent_s": float("nan")}
    truth = np.load(truth_path)
    positions, stages, gps_s = truth["positions"].astype(float), truth["stages"], truth["gps_time_s"]
    started = gps_s[np.argmax((stages == ShowStage.TAKEOFF).any(axis=1))]
    t_s = gps_s - started - commanded_s
    after = t_s >= 0
    distances, _ = closest_pairs(positions[after])
    landing = (stages == ShowStage.LANDING).any(axis=1) & after
    rest = int(np.argmax(landing)) if planned and landing.any() else int(np.argmax(after))
    lower = (positions[rest, :, 2] - positions[:, :, 2] > DESCENT_M) & (np.arange(len(t_s)) >= rest)[:, None]
    first = np.flatnonzero(lower.any(axis=1))
    distance_to_spot = np.linalg.norm(positions[-1, :, None, :2] - plan.takeoff[None, :, :2], axis=2)
    on_spot = distance_to_spot.min(axis=1) < ON_SPOT_M
    return {"min_sep_m": float(distances.min()), "landed": int((stages[-1] == ShowStage.LANDED).sum()),
            "on_spot": len(np.unique(np.argmin(distance_to_spot, axis=1)[on_spot])),
            "first_descent_s": float(t_s[first[0]]) if first.size else float("nan")}


def draw_instants(plan, count: int, seed: int) -> list[float]:
    """``count`` show times over the flight (from the first climb to the start of the planned ending)."""
    ending_s = next(a for name, a, _ in plan.phases if name == "return")
    return sorted(np.random.default_rng(seed).uniform(1.0, ending_s, count).round(2).tolist())


def grid_only(sizes: list[int], grid_s: float) -> None:
    """Time the stored landings' planning of the demo at each of ``sizes`` drones."""
    print("| drones | show s | grid points | distinct landings | methods | show planned in s | landings planned in s | MB |\n"
          "|---|---|---|---|---|---|---|---|", flush=True)
    for n in sizes:
        with ProcessPoolExecutor() as pool:
            began = time.perf_counter()
            plan = plan_show(config_path("shows", "demo.yaml"), n_drones=n, executor=pool)
            planned_s, began = time.perf_counter() - began, time.perf_counter()
            landings = plan_stored_landings(plan, grid_s, pool)
            grid_s_taken = time.perf_counter() - began
        size_mb = sum(len(f) for j in range(len(landings.meta)) for f in landings.landing_of(j).files) / 1e6
        methods = ", ".join(f"{m} {sum(x['method'] == m for x in landings.meta)}" for m in sorted({x["method"] for x in landings.meta}))
        print(f"| {n} | {plan.duration_s:.1f} | {len(landings.grid.samples)} | {len(landings.meta)} | {methods} | "
              f"{planned_s:.1f} | {grid_s_taken:.1f} | {size_mb:.1f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, nargs="+", default=[500])
    parser.add_argument("--instants", type=int, default=10)
    parser.add_argument("--links", nargs="+", default=["clean", "lossy-wifi"])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--show-times", type=float, nargs="+", help="these show times instead of random ones")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    parser.add_argument("--showdir", type=Path, help="a plan-show SHOWDIR with stored landings (default: plan them here)")
    parser.add_argument("--grid-s", type=float, default=DEFAULT_GRID_S)
    parser.add_argument("--grid-near-instants", action="store_true",
                        help="store only the grid points a land at the instants can rest on (2.5-5 s later): "
                             "the same landing path, without planning the whole grid")
    parser.add_argument("--save", type=Path, metavar="DIR", help="write the show and its stored landings as a SHOWDIR")
    parser.add_argument("--plan-only", action="store_true")
    parser.add_argument("--grid-only", action="store_true")
    args = parser.parse_args()
    if args.grid_only:
        grid_only(args.drones, args.grid_s)
        return
    n = args.drones[0]
    if args.showdir is not None:
        plan = show_plan_from(args.showdir)
        n = plan.positions.shape[1]
    else:
        plan = plan_show(config_path("shows", "demo.yaml"), n_drones=n)
    instants = args.show_times or draw_instants(plan, args.instants, args.seed)
    if args.plan_only:
        config = load_planner_config(None)
        print("| show time s | phase | method | planned in s | landing s | min separation m |\n|---|---|---|---|---|---|")
        for tau in instants:
            began = time.perf_counter()
            landing = plan_landing(formation_at(plan.positions, plan.dt, tau), plan.takeoff, plan.dt, config)
            phase = next(name for name, a, b in plan.phases if a <= tau <= b)
            print(f"| {tau:.2f} | {phase} | {landing.method} | {time.perf_counter() - began:.2f} | {landing.duration_s:.1f} | "
                  f"{landing.figures['min_separation_m']:.2f} |", flush=True)
        return
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("droneshow.workflow").setLevel(logging.INFO)
    live = with_landings(plan, None)
    if "stored" in args.modes and getattr(plan, "landings", None) is None:
        began = time.perf_counter()
        with ProcessPoolExecutor() as pool:
            within = [(tau + 2.5, tau + 5.0) for tau in instants] if args.grid_near_instants else None
            plan = with_landings(plan, plan_stored_landings(plan, args.grid_s, pool, within=within))
        print(f"stored landings: {len(plan.landings.meta)} planned in {time.perf_counter() - began:.1f} s", flush=True)
        if args.save is not None:
            save_show(args.save, plan)
            plan.landings.save(args.save)
    stored_assets = assets_from_plan(plan) if "stored" in args.modes else None
    live_assets = assets_from_plan(live)
    read_end, stdin_w = os.pipe()
    os.dup2(read_end, 0)  # the rehearsal's operator reads its lines from stdin
    print(f"{n} drones, land at show times {instants}\n"
          "| link | show time s | landing | min separation m | landed | on distinct own spots | command to first descent s |\n"
          "|---|---|---|---|---|---|---|", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="landing-bench-") as tmp:
        for link in args.links:
            faults = None if link == "clean" else REPO / "config" / "faults" / f"{link}.yaml"
            for tau in instants:
                for mode in args.modes:
                    assets = stored_assets if mode == "stored" else live_assets
                    figures = asyncio.run(fly_and_land(plan if mode == "stored" else live, assets, tau, mode != "vertical",
                                                       faults, Path(tmp), stdin_w))
                    rows.append((link, mode, figures))
                    print(f"| {link} | {tau:.2f} | {mode} | {figures['min_sep_m']:.2f} | "
                          f"{figures['landed']}/{n} | {figures['on_spot']} | {figures['first_descent_s']:.1f} |", flush=True)
    print("\n| link | landing | min separation m (worst) | landed (worst) | command to first descent s (min-max) |\n|---|---|---|---|---|")
    for link in args.links:
        for mode in args.modes:
            mine = [f for l, m, f in rows if l == link and m == mode]
            descent = [f["first_descent_s"] for f in mine]
            print(f"| {link} | {mode} | {min(f['min_sep_m'] for f in mine):.2f} | {min(f['landed'] for f in mine)}/{n} | "
                  f"{np.nanmin(descent):.1f}-{np.nanmax(descent):.1f} |")


if __name__ == "__main__":
    main()
