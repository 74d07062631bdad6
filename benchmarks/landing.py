"""`land` at random show instants: the planned landing against the vertical one, from the simulator's truth.

    python -m benchmarks.landing [--drones 500] [--instants 10] [--links clean lossy-wifi] [--seed 1]
    python -m benchmarks.landing --plan-only [--drones 500] [--instants 10]

For each link (clean, or a config/faults file such as lossy-wifi) and each of ``--instants`` show times
drawn at random over the demo's flight (takeoff, transitions and holds), it flies the demo with a
simulated fleet in this process, sends ``land`` at that show time, and measures from the truth:
- the smallest distance between two airborne (> 0.5 m) drones from the command until all are down;
- how many landed, and how many landed within 0.3 m of their own takeoff spot;
- from the command to the first descent: the first truth sample at which a drone is lower by 0.2 m
  than where it rested (planned), or than where it was at the command (vertical).
"planned" is this code's `land`; "vertical" is NAV_LAND to every drone (what `land` did before), flown
in the same run. ``--plan-only`` times planner.landing alone at the drawn instants (no flight).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.pause_separation import closest_pairs
from config import config_path
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.link import MavlinkLink
from gcs.assets import assets_from_plan
from planner.config import load_planner_config
from planner.landing import formation_at, plan_landing
from planner.show import plan_show
from sitl.faults import load_faults
from sitl.fleet import SimFleet

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "gcs"))
from showkit import forwarding_rtk, workflow  # noqa: E402  (the tests' station: a workflow on a loopback link)

DESCENT_M = 0.2
ON_SPOT_M = 0.3
RUN_TIMEOUT_S = 600.0


async def fly_and_land(assets, n: int, land_at_s: float, planned: bool, faults) -> dict:
    """One flight of ``assets`` with ``land`` at show time ``land_at_s``; the truth figures."""
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin, faults=faults) as sim:
            async with forwarding_rtk(link):
                operator: asyncio.Queue[str] = asyncio.Queue()
                flow = workflow(link, assets, n, operator=operator, discover_timeout_s=60.0)
                show = asyncio.create_task(flow.run())
                await sim.wait_until(lambda s: flow.result.start_gps_s is not None and
                                     s.vehicles[0].gps_time_s - flow.result.start_gps_s > land_at_s, RUN_TIMEOUT_S)
                commanded_gps_s = sim.physics_gps_s
                if planned:
                    operator.put_nowait("land")
                else:
                    await flow.commands.command_fleet(flow.monitored, MavCmd.NAV_LAND)
                result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
                truth = sim.recorder.arrays()
                slot_of_port = {d.port: slot for d, slot in result.mapping.slots.items()}
                slots = [slot_of_port[port] for _, port in sim.endpoints]
    after = truth["gps_time_s"] >= commanded_gps_s
    positions, t_s = truth["positions"][after].astype(float), truth["gps_time_s"][after] - commanded_gps_s
    distances, _ = closest_pairs(positions)
    reference = positions[0] if not planned else positions[np.argmax(t_s >= 5.0)]  # the pause rests 5 s after
    lower = (reference[None, :, 2] - positions[:, :, 2] > DESCENT_M) & (t_s[:, None] >= (0.0 if not planned else 5.0))
    first = np.flatnonzero(lower.any(axis=1))
    on_spot = np.linalg.norm(positions[-1, :, :2] - assets.takeoff[slots, :2], axis=1) < ON_SPOT_M
    return {"min_sep_m": float(distances.min()), "landed": len(result.landed), "on_spot": int(on_spot.sum()),
            "first_descent_s": float(t_s[first[0]]) if first.size else float("nan")}


def draw_instants(plan, count: int, seed: int) -> list[float]:
    """``count`` show times over the flight (from the first climb to the start of the planned ending)."""
    ending_s = next(a for name, a, _ in plan.phases if name == "return")
    return sorted(np.random.default_rng(seed).uniform(1.0, ending_s, count).round(2).tolist())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=500)
    parser.add_argument("--instants", type=int, default=10)
    parser.add_argument("--links", nargs="+", default=["clean", "lossy-wifi"])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--plan-only", action="store_true")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    plan = plan_show(config_path("shows", "demo.yaml"), n_drones=args.drones)
    plan.policy.update(countdown_s=10, rtk_required=False)
    instants = draw_instants(plan, args.instants, args.seed)
    if args.plan_only:
        config = load_planner_config(None)
        print(f"| show time s | phase | method | planned in s | landing s | min separation m |\n|---|---|---|---|---|---|")
        for tau in instants:
            began = time.perf_counter()
            landing = plan_landing(formation_at(plan.positions, plan.dt, tau), plan.takeoff, plan.dt, config)
            phase = next(name for name, a, b in plan.phases if a <= tau <= b)
            print(f"| {tau:.2f} | {phase} | {landing.method} | {time.perf_counter() - began:.2f} | {landing.duration_s:.1f} | "
                  f"{landing.figures['min_separation_m']:.2f} |", flush=True)
        return
    assets = assets_from_plan(plan)
    print(f"{args.drones} drones, land at show times {instants}\n"
          "| link | show time s | landing | min separation m | landed | on own spot | command to first descent s |\n"
          "|---|---|---|---|---|---|---|", flush=True)
    for link in args.links:
        faults = None if link == "clean" else load_faults(REPO / "config" / "faults" / f"{link}.yaml")
        for tau in instants:
            for planned in (True, False):
                figures = asyncio.run(fly_and_land(assets, args.drones, tau, planned, faults))
                print(f"| {link} | {tau:.2f} | {'planned' if planned else 'vertical'} | {figures['min_sep_m']:.2f} | "
                      f"{figures['landed']}/{args.drones} | {figures['on_spot']} | {figures['first_descent_s']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
