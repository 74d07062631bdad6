"""Taking over a fleet already flying a show, after the station was killed or restarted (``droneshow reattach``).

Nothing is uploaded and nothing is armed: the drones are learnt from their telemetry, their show
files' (and landing bundles') CRCs, the start time and their show clock (a pause in progress, ``SHOW_CLK_*``) are read back,
they are mapped to slots (configured ids, else the show file each holds, else where each slot should
be now), and the show is monitored to the end with the workflow's own monitor and operator commands.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from fleet.mavlink import params as P
from fleet.mavlink.ftp import mavftp_crc32
from fleet.show_clock import RateRamp
from fleet.stage import ShowStage
from fleet.state import DroneId
from gcs.flown import plan_at
from gcs.mapping import SlotMapping, fill_by_position, map_by_crc, map_by_id
from gcs.workflow import ShowWorkflow, WorkflowResult

T = TypeVar("T")
REATTACH_LISTEN_S = 5.0
"""How long a reattaching station listens for the fleet's heartbeats (1 Hz) before it takes over."""


async def reattach(flow: ShowWorkflow) -> WorkflowResult:
    """Take over the fleet that ``flow``'s show is flying, without re-uploading, and monitor it to the end."""
    flow.phase = "reattach"
    # the show flies on unmonitored meanwhile: listen a few heartbeats long, not for drones that died
    listen_s = min(flow.options.discover_timeout_s, REATTACH_LISTEN_S)
    heard = await flow.link.wait_for_drones(flow.options.expected_drones, listen_s)
    now_s = time.monotonic()
    drones = [d for d in heard if flow.link.fleet[d].link_age_s(now_s) <= flow.options.preflight.link_timeout_s]
    flow.say(f"{len(drones)} drones heard, {flow.options.expected_drones} expected")
    await flow.await_telemetry(drones, need_rtk=False)
    for name in (P.SHOW_CRC, P.SHOW_START_S, P.SHOW_START_MS, *P.SHOW_CLOCK_PARAMS):
        _, silent = await flow.params.get_fleet(drones, name)
        for drone in silent:
            flow.result.fail(drone, f"{name} not read back")
    start_gps_s = agreed_start_gps_s(flow, drones)
    if start_gps_s is None:
        flow.say("no drone reports a start time: nothing to reattach to")
        return flow.result
    flow.result.start_gps_s = start_gps_s
    learn_show_clock(flow, drones)
    mapping = reattach_mapping(flow, drones, float(flow.show_clock.show_time(flow.fleet_gps_now_s(drones) - start_gps_s)))
    for line in mapping.lines():
        flow.say(line)
    for slot in mapping.missing:
        flow.result.fail(f"slot {slot}", "no drone of it heard when reattaching")
    flow.result.mapping = mapping
    flying = [d for d in mapping.slots if flow.link.fleet[d].armed or flow.link.fleet[d].stage != ShowStage.IDLE]
    show_time_s = float(flow.show_clock.show_time(flow.fleet_gps_now_s(drones) - start_gps_s))
    flow.say(f"reattached at show time {show_time_s:.1f} s (GPS start {start_gps_s:.3f} s"
             f"{', paused' if flow.show_held else ''}): {len(flying)} drones in the show")
    flow.result.go = True
    flow.result.flying = flying
    await flow.recheck_bundles(mapping, flying, rewrite=False)  # a stored landing then sends those holding theirs no file
    if flying:
        await flow.monitor(flying, mapping, start_gps_s)
    return flow.result


def agreed_start_gps_s(flow: ShowWorkflow, drones: list[DroneId]) -> float | None:
    """The GPS start time (s) most drones hold (SHOW_START_S/MS); None when none holds one."""

    def start_of(params: dict) -> float:
        return P.params_to_gps_start(int(params.get(P.SHOW_START_S, 0)), int(params.get(P.SHOW_START_MS, 0)))

    return _most_held(flow, drones, start_of, "the start time")


def learn_show_clock(flow: ShowWorkflow, drones: list[DroneId]) -> None:
    """The show clock most drones report (SHOW_CLK_*, their last pause or continue) becomes ``flow``'s,
    so that a show paused before the takeoff is monitored at its paused show time and ``continue`` resumes it."""

    def ramp_of(params: dict) -> RateRamp | None:
        return P.params_to_ramp({name: params.get(name, P.SHOW_PARAMS[name].default) for name in P.SHOW_CLOCK_PARAMS})

    ramp = _most_held(flow, drones, ramp_of, "the show clock")
    if ramp is None:
        return
    flow.show_clock.ramps.append(ramp)
    flow.show_held = ramp.to_rate == 0.0
    flow.say(f"the show {'paused' if flow.show_held else 'continued'} at {ramp.start_s:.3f} s after the start "
             f"(show time {ramp.show_time_s:.3f} s), as the drones report it")


def _most_held(flow: ShowWorkflow, drones: list[DroneId], read: Callable[[dict], T], what: str) -> T | None:
    """What most ``drones`` hold, ``read`` from their parameters (a ValueError: nothing); None when none holds anything.
    A disagreement is said, naming ``what``."""
    held = Counter()
    for drone in drones:
        try:
            held[read(flow.link.fleet[drone].params)] += 1
        except ValueError:
            continue
    if not held:
        return None
    (value, holders), *others = held.most_common()
    if others:
        flow.say(f"drones disagree on {what}: {holders}/{len(drones)} hold {value}, taking it")
    return value


def reattach_mapping(flow: ShowWorkflow, drones: list[DroneId], show_time_s: float) -> SlotMapping:
    """Drones → slots without an upload: by configured id, else by the show file each holds (SHOW_CRC),
    then the rest by position against where each slot should be at ``show_time_s``."""
    n_slots = len(flow.assets.files)
    if flow.options.configured is not None:
        mapping = map_by_id(drones, flow.options.configured, n_slots)
    else:
        slot_crcs = [mavftp_crc32(data) for data in flow.assets.files]
        mapping = map_by_crc(drones, {d: flow.link.fleet[d].show_crc for d in drones}, slot_crcs)
    known = len(mapping.slots)
    if mapping.leftover and mapping.missing:
        planned = plan_at(flow.assets.positions, flow.assets.dt, np.full(n_slots, show_time_s), np.arange(n_slots))
        positions = dict(zip(mapping.leftover, flow.positions_of(mapping.leftover)))
        mapping = fill_by_position(mapping, positions, planned, flow.options.max_mapping_distance_m)
    by = "configured id" if flow.options.configured is not None else "the show file it holds"
    flow.say(f"{known} drones mapped by {by}, {len(mapping.slots) - known} by position at show time {show_time_s:.1f} s")
    return mapping
