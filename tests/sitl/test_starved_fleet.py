"""A simulator starved of CPU still flies in real time: its record matches the plan at the recorded times.

At 500 drones on a busy machine one step of the fleet costs more than its 40 ms period. The
physics used to advance 40 ms per step whatever time had passed, so the fleet flew in slow
motion, fell further behind each step, and the measured start spread grew to hundreds of ms.
Here each step of a small fleet is made to cost 100 ms.
"""

import asyncio
import time

import numpy as np

from fleet import gpstime
from fleet.mavlink import params as P
from fleet.mavlink.codec import mavlink2
from fleet.mavlink.commands import MavResult, arm_disarm, set_message_interval
from gcs.flown import max_deviation_m, simulator_timing, start_shifts_s
from sitl.fleet import SimFleet
from fleet.drone.show_loader import SHOW_PATH
from sitl_helpers import FtpPeer, command, set_param, show_file_bytes

DT = 0.04
N = 6
STAGGER_S = 0.3  # drone k leaves the ground k * STAGGER_S later, like a takeoff order
REST_S, CLIMB_S, CLIMB_M, HOVER_S = 0.5, 4.0, 4.0, 1.0
STEP_COST_S = 0.1  # what one step of 500 drones costs on a starved core, 2.5 periods


def staggered_plan(takeoff: np.ndarray) -> np.ndarray:
    """(steps, N, 3): each drone rests, then climbs CLIMB_M in CLIMB_S (min-jerk, peak jerk 3.75 m/s^3,
    within the planner's limits) and hovers; drone k leaves the ground k * STAGGER_S later."""
    t = np.arange(0.0, REST_S + (N - 1) * STAGGER_S + CLIMB_S + HOVER_S, DT)
    tau = np.clip((t[:, None] - REST_S - STAGGER_S * np.arange(N)[None, :]) / CLIMB_S, 0.0, 1.0)  # (steps, N)
    positions = np.repeat(np.asarray(takeoff, dtype=np.float64)[None], t.size, axis=0)
    positions[:, :, 2] += CLIMB_M * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    return positions


class StarvedFleet(SimFleet):
    """A fleet whose every physics step takes ``step_cost_s`` of the event loop (it blocks, as CPU work does)."""

    step_cost_s = 0.0

    def step(self) -> None:
        time.sleep(self.step_cost_s)
        super().step()


async def test_a_starved_simulator_flies_on_time_and_its_record_shows_no_start_spread(peer):
    async with StarvedFleet(N, gcs=peer.address) as fleet:
        plan = staggered_plan(fleet.takeoff_show)
        for k, drone in enumerate(fleet.endpoints):
            sysid = fleet.vehicles[k].system_id
            await FtpPeer(peer, drone, sysid).upload(SHOW_PATH, show_file_bytes(plan[:, k], DT, slot=k))
        start_gps_s = round((gpstime.unix_to_gps(time.time()) + 2.0) * 1000) / 1000
        for k, drone in enumerate(fleet.endpoints):
            sysid = fleet.vehicles[k].system_id
            for name, value in P.gps_start_to_params(start_gps_s).items():
                await set_param(peer, drone, name, value, sysid)
            assert await set_param(peer, drone, P.SHOW_AUTH, 1, sysid) == 1
            assert (await command(peer, drone, arm_disarm(sysid, 1, True))).result == MavResult.ACCEPTED
        fleet.step_cost_s = STEP_COST_S
        end_gps_s = start_gps_s + (len(plan) - 1) * DT
        await fleet.wait_until(lambda f: f.world.clock.true_gps_s() > end_gps_s + 0.5, timeout_s=30.0)
        truth = fleet.recorder.arrays()

    t_s = truth["gps_time_s"] - start_gps_s
    flown = truth["positions"].astype(np.float64)
    during = (t_s > 0) & (t_s < (len(plan) - 1) * DT)
    assert simulator_timing({"gps_time_s": truth["gps_time_s"][during], "dt_s": DT})["sim_mean_step_ms"] > 2 * 1000 * DT
    shifts_ms = 1000 * start_shifts_s(plan, DT, t_s, flown)
    # at 25 Hz steps these are within 1 ms; 10 Hz steps lead the plan by a few ms (measured -7.5..0)
    assert np.all(np.abs(shifts_ms) <= 10.0), shifts_ms
    assert shifts_ms.max() - shifts_ms.min() <= 10.0
    assert max_deviation_m(plan, DT, t_s, flown) < 0.15


async def test_a_starved_simulator_reports_its_gnss_clock_as_the_message_leaves(peer):
    """SYSTEM_TIME's GNSS time and boot time are both read at sending, so their difference stays put
    however late the physics steps run (the station's preflight compares GNSS clocks to 50 ms)."""
    async with StarvedFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        ack = await command(peer, drone, set_message_interval(1, 1, mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME, 50_000))
        assert ack.result == MavResult.ACCEPTED
        fleet.step_cost_s = 0.25
        mark = peer.mark()
        await peer.expect("SYSTEM_TIME", since=mark, timeout_s=3.0)  # the first one may predate the starvation
        mark = peer.mark()
        async with asyncio.timeout(10.0):
            while peer.count("SYSTEM_TIME", since=mark) < 12:
                await peer.expect("SYSTEM_TIME", since=peer.mark())
    boot_instants_s = [m.time_unix_usec / 1e6 - m.time_boot_ms / 1e3 for m, _ in peer.received[mark:] if m.get_type() == "SYSTEM_TIME"]
    assert max(boot_instants_s) - min(boot_instants_s) < 0.005
