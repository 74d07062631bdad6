"""A signed or unsigned station, a simulated fleet with faults, and measurements shared by the reliability tests."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import yaml
from showkit import REPO, forwarding_rtk, station, workflow  # noqa: F401 (the reliability tests' station)

from fleet.mavlink.codec import MavCodec
from fleet.mavlink.link import MavlinkLink
from fleet.stage import ShowStage
from gcs.flown import closest_pairs, max_deviation_m, start_shifts_s
from gcs.workflow import ShowWorkflow, WorkflowResult
from sitl.faults import LinkFaults, RtkOutage
from sitl.fleet import SimFleet

RUN_TIMEOUT_S = 120.0


def sim_columns(result: WorkflowResult, sim: SimFleet) -> list[int]:
    """The show slot of each simulated drone (truth column k is simulated drone k)."""
    slot_of_port = {d.port: slot for d, slot in result.mapping.slots.items()}
    return [slot_of_port[port] for _, port in sim.endpoints]


def flown_figures(result: WorkflowResult, sim: SimFleet, assets, drones: list[int] | None = None) -> dict[str, float]:
    """Start spread (ms) and max deviation from plan (m) of simulated ``drones`` (default all), from ground truth."""
    truth = sim.recorder.arrays()
    drones = list(range(sim.n)) if drones is None else drones
    slots = [sim_columns(result, sim)[k] for k in drones]
    t_s = truth["gps_time_s"] - result.start_gps_s
    flown = truth["positions"][:, drones].astype(float)
    shifts = start_shifts_s(assets.positions[:, slots], assets.dt, t_s, flown)
    return {
        "start_spread_ms": float(1000 * (shifts.max() - shifts.min())),
        "max_deviation_m": max_deviation_m(assets.positions[:, slots], assets.dt, t_s, flown),
    }


def landed_at_s(result: WorkflowResult, sim: SimFleet, k: int) -> float:
    """Show time (s) from which simulated drone ``k`` stays LANDED in the ground truth."""
    truth = sim.recorder.arrays()
    t_s = truth["gps_time_s"] - result.start_gps_s
    landed = truth["stages"][:, k] == ShowStage.LANDED
    not_landed = np.flatnonzero(~landed)
    return float(t_s[not_landed[-1] + 1]) if not_landed.size else float(t_s[0])


async def when_all_in_stage(sim: SimFleet, stage: ShowStage, timeout_s: float = 60.0) -> None:
    await sim.wait_until(lambda s: all(v.stage == stage for v in s.vehicles if v.alive), timeout_s=timeout_s)


def die_in(sim: SimFleet, k: int, in_s: float) -> None:
    """Drone ``k``'s fault plan gains ``die_at_s`` ``in_s`` seconds from now (fleet time), as a fault file would set it."""
    vehicle = sim.vehicles[k]
    vehicle.faults = dataclasses.replace(vehicle.faults, die_at_s=sim.world.sim_time_s() + in_s)


def motor_failure_in(sim: SimFleet, k: int, in_s: float) -> None:
    """Drone ``k``'s fault plan gains ``motor_failure_at_s`` ``in_s`` seconds from now (fleet time), as a fault file would set it."""
    vehicle = sim.vehicles[k]
    vehicle.faults = dataclasses.replace(vehicle.faults, motor_failure_at_s=sim.world.sim_time_s() + in_s)


def bad_wifi_link() -> dict:
    """The datagram faults of ``config/faults/bad-wifi.yaml``: 30 % loss each way, 60-160 ms, duplicates, reordering, corruption."""
    return yaml.safe_load((REPO / "config" / "faults" / "bad-wifi.yaml").read_text())["fleet"]["link"]


def bad_wifi_from_now(sim: SimFleet) -> None:
    """Every drone's link suffers :func:`bad_wifi_link` from now on (a show set up on a clean link, flown on a bad one)."""
    for vehicle in sim.vehicles:
        vehicle.shaper.faults = LinkFaults(**bad_wifi_link())


def commands_reaching(vehicle, command: int) -> list[int]:
    """A spy on one simulated drone's socket: each COMMAND_LONG ``command`` that reaches it, dead or alive,
    appends its confirmation number (the station's attempt) to the returned list."""
    codec, received = MavCodec(255, 190), []
    deliver = vehicle.datagram_received

    def datagram_received(data: bytes, addr) -> None:
        received.extend(m.confirmation for m in codec.parse_datagram(data)
                        if m.get_type() == "COMMAND_LONG" and m.command == command)
        deliver(data, addr)

    vehicle.datagram_received = datagram_received
    return received


def reboot_in(sim: SimFleet, k: int, in_s: float) -> None:
    """Drone ``k``'s fault plan gains ``reboot_at_s`` ``in_s`` seconds from now (fleet time), as a fault file would set it."""
    vehicle = sim.vehicles[k]
    vehicle.faults = dataclasses.replace(vehicle.faults, reboot_at_s=sim.world.sim_time_s() + in_s)


def rtk_outage_in(sim: SimFleet, in_s: float, duration_s: float) -> None:
    """Every drone's fault plan gains an RTK outage of ``duration_s`` starting ``in_s`` seconds from now."""
    outage = RtkOutage(sim.world.sim_time_s() + in_s, duration_s)
    for vehicle in sim.vehicles:
        vehicle.faults = dataclasses.replace(vehicle.faults, rtk_outages=(*vehicle.faults.rtk_outages, outage))


async def land_mid_phase(assets, n: int, phases, phase: str) -> tuple[ShowWorkflow, WorkflowResult, SimFleet, dict, float]:
    """Fly ``assets`` on n simulated drones and say ``land`` in the middle of ``phase`` (of the plan's ``phases``);
    the workflow, its result, the fleet, its truth and the GPS time of the command, once the show is over."""
    start_s, end_s = next((a, b) for name, a, b in phases if name == phase)
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin) as sim:
            async with forwarding_rtk(link):
                operator: asyncio.Queue[str] = asyncio.Queue()
                flow = workflow(link, assets, n, operator=operator)
                show = asyncio.create_task(flow.run())
                await sim.wait_until(lambda s: flow.result.start_gps_s is not None and
                                     s.vehicles[0].gps_time_s - flow.result.start_gps_s > (start_s + end_s) / 2, RUN_TIMEOUT_S)
                commanded_gps_s = sim.physics_gps_s
                operator.put_nowait("land")
                result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
                truth = sim.recorder.arrays()
    return flow, result, sim, truth, commanded_gps_s


def landed_apart_on_own_spots(result: WorkflowResult, sim: SimFleet, truth: dict, assets, since_gps_s: float,
                              min_separation_m: float, on_spot_m: float) -> np.ndarray:
    """Assert that from ``since_gps_s`` on (the truth) no two drones came within ``min_separation_m`` and each
    landed within ``on_spot_m`` of its own takeoff spot; the positions (T, n, 3) from then."""
    positions = truth["positions"][truth["gps_time_s"] >= since_gps_s].astype(float)
    distances, pairs = closest_pairs(positions)
    assert distances.min() >= min_separation_m, (distances.min(), pairs[int(np.argmin(distances))])
    off_spot_m = np.linalg.norm(positions[-1, :, :2] - assets.takeoff[sim_columns(result, sim), :2], axis=1)
    assert off_spot_m.max() < on_spot_m, off_spot_m.round(2)  # each on its own spot: distinct and free
    assert np.all(truth["stages"][-1] == ShowStage.LANDED)
    return positions
