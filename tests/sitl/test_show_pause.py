"""The synchronised pause (DO_PAUSE_CONTINUE) on the simulated drones, over real UDP: two drones whose
paths cross 1.6 s apart are paused mid-convergence by commands that reach them at different times;
they brake along their own paths to the plan's positions of one show time, keep the plan's
separation, rest, and continue. A pause that arrives late is applied at once and counted."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fleet.mavlink import params as P
from fleet.mavlink.commands import MavResult, arm_disarm, pause_continue
from fleet.show_clock import PAUSE_RAMP_S, ShowClock
from fleet.stage import ShowStage
from fleet.drone.core import RTK_LOSS_PAUSE_FALLBACK_S
from sitl.fleet import SimFleet
from sitl_helpers import command, set_param
from test_show_flight import DT, prepared_drone

ALTITUDE_M = 4.0
CRUISE_MPS = 2.5
CROSSING_LAG_S = 1.6  # B passes the crossing point this long after A: planned closest approach 2.5 * 1.6 / sqrt(2) = 2.83 m
FROM_CROSSING_M = 6.0
START_IN_S = 2.0  # from the last drone prepared
PATH_TOLERANCE_M = 0.15  # truth to the planned path (the simulated controller tracks within a few cm)


def smooth_step(u):
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


def leg(direction, lag_s: float, duration_s: float = 16.0) -> np.ndarray:
    """(steps, 3) samples: climb 3 s to ALTITUDE_M, then along ``direction`` from FROM_CROSSING_M before the
    crossing point (the origin) at CRUISE_MPS (1.5 s speed ramps, 2.6 m/s^2), starting ``lag_s`` late."""
    t = np.arange(0.0, duration_s, DT)
    direction = np.asarray(direction, dtype=np.float64)
    speed = CRUISE_MPS * smooth_step((t - 3.5 - lag_s) / 1.5)
    along = np.cumsum(speed) * DT - FROM_CROSSING_M
    positions = along[:, None] * direction
    positions[:, 2] = ALTITUDE_M * smooth_step((t - 0.5) / 3.0)
    return positions


def crossing_plans() -> list[np.ndarray]:
    """A along +x, B along +y 1.6 s later (converging on the origin), C far off along +x (the late one)."""
    c = leg((1.0, 0.0, 0.0), 0.0)
    c[:, 1] += 20.0
    return [leg((1.0, 0.0, 0.0), 0.0), leg((0.0, 1.0, 0.0), CROSSING_LAG_S), c]


def min_gap_m(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, axis=-1).min())


async def wait_for_elapsed(fleet, start_gps_s: float, elapsed_s: float) -> None:
    await fleet.wait_until(lambda f: f.vehicles[0].gps_time_s - start_gps_s >= elapsed_s, timeout_s=elapsed_s + 10.0)


async def test_a_pause_received_at_different_times_keeps_converging_drones_on_their_paths_and_apart(peer):
    plans = crossing_plans()
    takeoff = np.array([plan[0] for plan in plans])
    pause_at_s, continue_at_s = 5.5, 10.5  # A at x = -2.5 m, B 4.0 m short of the crossing; rest at show time 7.5 s
    async with SimFleet(3, gcs=peer.address, takeoff=takeoff) as fleet:
        for k, plan in enumerate(plans):
            _, start_gps_s = await prepared_drone(peer, fleet, k, positions=plan, start_in_s=START_IN_S)
        for k in range(3):  # one start time for all (each call above set its own)
            for name, value in P.gps_start_to_params(start_gps_s).items():
                await set_param(peer, fleet.endpoints[k], name, value, k + 1)
            assert (await command(peer, fleet.endpoints[k], arm_disarm(k + 1, 1, True))).result == MavResult.ACCEPTED
        # A hears the pause 1.5 s ahead, B 0.6 s ahead (a margin for a loaded machine), C only 0.3 s after the instant it names
        await wait_for_elapsed(fleet, start_gps_s, pause_at_s - 1.5)
        ack_a = await command(peer, fleet.endpoints[0], pause_continue(1, 1, False, pause_at_s))
        await wait_for_elapsed(fleet, start_gps_s, pause_at_s - 0.6)
        ack_b = await command(peer, fleet.endpoints[1], pause_continue(2, 1, False, pause_at_s))
        await wait_for_elapsed(fleet, start_gps_s, pause_at_s + 0.3)
        ack_c = await command(peer, fleet.endpoints[2], pause_continue(3, 1, False, pause_at_s))
        repeated = await command(peer, fleet.endpoints[0], pause_continue(1, 1, False, pause_at_s + 2.0))  # a copy: no effect
        assert [a.result for a in (ack_a, ack_b, ack_c, repeated)] == [MavResult.ACCEPTED] * 4
        assert (ack_a.result_param2, ack_b.result_param2) == (0, 0)
        assert 250 <= ack_c.result_param2 <= 450  # ms late, as the drone reports it
        assert [v.late_pauses for v in fleet.vehicles] == [0, 0, 1]

        await wait_for_elapsed(fleet, start_gps_s, pause_at_s + PAUSE_RAMP_S + 0.5)
        at_rest = [v.position.copy() for v in fleet.vehicles]
        assert all(v.stage == ShowStage.HOLD for v in fleet.vehicles)
        assert np.abs(fleet.world.physics.velocity[:2]).max() < 0.05
        clock = ShowClock()
        clock.change_rate(pause_at_s, 0.0)
        rest_s = float(clock.show_time(pause_at_s + PAUSE_RAMP_S))  # 2 s of show time after the pause began
        for k in range(2):  # each rests where its plan is at that one show time
            assert np.linalg.norm(at_rest[k] - plans[k][round(rest_s / DT)]) < PATH_TOLERANCE_M, k

        await wait_for_elapsed(fleet, start_gps_s, continue_at_s - 0.5)
        for k in range(2):
            ack = await command(peer, fleet.endpoints[k], pause_continue(k + 1, 1, True, continue_at_s))
            assert ack.result == MavResult.ACCEPTED
        await wait_for_elapsed(fleet, start_gps_s, continue_at_s + PAUSE_RAMP_S + 0.5)
        assert [v.stage for v in fleet.vehicles[:2]] == [ShowStage.SHOW, ShowStage.SHOW]
        record = fleet.recorder.arrays()

    flown = record["positions"][:, :2].astype(float)
    airborne = np.all(flown[:, :, 2] > 1.0, axis=1)
    assert min_gap_m(flown[airborne, 0], flown[airborne, 1]) >= min_gap_m(plans[0], plans[1]) - 0.1
    for k in range(2):  # every recorded position lies on its own planned path
        off_path_m, _ = cKDTree(plans[k]).query(flown[:, k])
        assert off_path_m.max() < PATH_TOLERANCE_M, (k, off_path_m.max())


async def test_a_pause_is_refused_when_the_drone_does_not_fly_the_show(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        ack = await command(peer, fleet.endpoints[0], pause_continue(1, 1, False, 0.0))
        assert ack.result == MavResult.DENIED  # on the ground, no show: nothing to pause


@pytest.mark.parametrize("param1", [2.0, float("nan")])
async def test_a_pause_with_an_invalid_param1_is_denied(peer, param1):
    async with SimFleet(1, gcs=peer.address) as fleet:
        message = pause_continue(1, 1, False, 0.0)
        message.param1 = param1
        assert (await command(peer, fleet.endpoints[0], message)).result == MavResult.DENIED


async def test_rtk_loss_under_hold_flies_on_then_pauses_on_its_own_when_no_pause_comes(peer):
    plan = leg((1.0, 0.0, 0.0), 0.0, duration_s=14.0)
    async with SimFleet(1, gcs=peer.address, takeoff=plan[:1]) as fleet:
        drone = fleet.endpoints[0]
        _, start_gps_s = await prepared_drone(peer, fleet, positions=plan, start_in_s=0.5)
        await set_param(peer, drone, P.SHOW_RTK_LOSS, 1)  # the drone never has RTK here, and no station pauses it
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        await fleet.wait_until(lambda f: f.vehicles[0].stage == ShowStage.HOLD, timeout_s=12.0)
        await fleet.wait_until(lambda f: np.linalg.norm(f.world.physics.velocity[0]) < 0.05, PAUSE_RAMP_S + 1.0)
        record = fleet.recorder.arrays()
        assert fleet.vehicles[0].fallback_pauses == 1
    stages, t_s = record["stages"][:, 0], record["gps_time_s"] - start_gps_s
    in_show_s = t_s[np.argmax(stages == ShowStage.SHOW)]
    paused_s = t_s[np.argmax(stages == ShowStage.HOLD)]
    assert abs(paused_s - in_show_s - RTK_LOSS_PAUSE_FALLBACK_S) < 0.15  # flew on, then paused on its own
    off_path_m, _ = cKDTree(plan).query(record["positions"][:, 0].astype(float))
    assert off_path_m.max() < PATH_TOLERANCE_M
    assert record["positions"][-1, 0, 2] > 3.0  # paused in the air, on its path
