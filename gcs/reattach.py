"""Taking over a fleet already flying a show, after the station was killed or restarted (``droneshow reattach``).

Nothing is uploaded and nothing is armed: the drones are learnt from their telemetry, their show
files' CRCs and the start time are read back, they are mapped to slots (configured ids, else the
show file each holds, else where each slot should be now), and the show is monitored to the end
with the workflow's own monitor and operator commands.
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from fleet.mavlink import params as P
from fleet.mavlink.ftp import mavftp_crc32
from fleet.stage import ShowStage
from fleet.state import DroneId
from gcs.flown import plan_at
from gcs.mapping import SlotMapping, fill_by_position, map_by_crc, map_by_id
from gcs.workflow import ShowWorkflow, WorkflowResult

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
    for name in (P.SHOW_CRC, P.SHOW_START_S, P.SHOW_START_MS):
        _, silent = await flow.params.get_fleet(drones, name)
        for drone in silent:
            flow.result.fail(drone, f"{name} not read back")
    start_gps_s = agreed_start_gps_s(flow, drones)
    if start_gps_s is None:
        flow.say("no drone reports a start time: nothing to reattach to")
        return flow.result
    flow.result.start_gps_s = start_gps_s
    mapping = reattach_mapping(flow, drones, flow.fleet_gps_now_s(drones) - start_gps_s)
    for line in mapping.lines():
        flow.say(line)
    for slot in mapping.missing:
        flow.result.fail(f"slot {slot}", "no drone of it heard when reattaching")
    flow.result.mapping = mapping
    flying = [d for d in mapping.slots if flow.link.fleet[d].armed or flow.link.fleet[d].stage != ShowStage.IDLE]
    flow.say(f"reattached at show time {flow.fleet_gps_now_s(drones) - start_gps_s:.1f} s "
             f"(GPS start {start_gps_s:.3f} s): {len(flying)} drones in the show")
    flow.result.go = True
    flow.result.flying = flying
    if flying:
        await flow.monitor(flying, mapping, start_gps_s)
    return flow.result


def agreed_start_gps_s(flow: ShowWorkflow, drones: list[DroneId]) -> float | None:
    """The GPS start time (s) most drones hold (SHOW_START_S/MS); None when none holds one."""
    starts = Counter()
    for drone in drones:
        params = flow.link.fleet[drone].params
        try:
            starts[P.params_to_gps_start(int(params.get(P.SHOW_START_S, 0)), int(params.get(P.SHOW_START_MS, 0)))] += 1
        except ValueError:
            continue
    if not starts:
        return None
    (start_gps_s, holders), *others = starts.most_common()
    if others:
        flow.say(f"drones disagree on the start time: {holders}/{len(drones)} hold {start_gps_s:.3f} s, taking it")
    return start_gps_s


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
