"""The landing file on a simulated drone, over real UDP: written while armed to /show/landing.bin, flown from
the instant ACTIVATE_LANDING names once the paused show rests on its first point, and refused otherwise."""

import math

import numpy as np

from fleet import showfile
from fleet.mavlink.commands import (
    LANDING_FILE_PATH, MavCmd, MavResult, activate_landing_params, arm_disarm, command_long, pause_continue,
)
from fleet.show_clock import PAUSE_RAMP_S
from fleet.stage import ShowStage
from planner.limits import Limits
from planner.reshuffle import straight_moves
from sitl.fleet import DEFAULT_ORIGIN, SimFleet
from sitl_helpers import FtpPeer, command
from test_show_flight import DT, SPOT, prepared_drone, stage_of

ALTITUDE_M = 4.0
LANDING_ID = 0x5A5A1234
ON_PATH_M = 0.15


def hover_show() -> np.ndarray:
    """(steps, 3): climb ALTITUDE_M above SPOT, hover 30 s, descend."""
    up = SPOT + (0.0, 0.0, ALTITUDE_M)
    climb = straight_moves(SPOT[None], up[None], DT, Limits())[:, 0]
    return np.concatenate([climb, np.repeat(up[None], int(30 / DT), axis=0), climb[::-1]])


def landing_file(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, bytes]:
    positions = straight_moves(start[None], end[None], DT, Limits())[:, 0]
    colors = np.full(positions.shape, 32, dtype=np.uint8)
    return positions, showfile.encode(showfile.fit_show(positions, colors, DT, 0, LANDING_ID, DEFAULT_ORIGIN, 0.0))


def activate(show_id: int, at_s: float):
    return command_long(1, 1, MavCmd.ACTIVATE_LANDING, *activate_landing_params(show_id, at_s))


async def elapsed_at_least(fleet, start_gps_s: float, elapsed_s: float) -> None:
    await fleet.wait_until(lambda f: f.vehicles[0].gps_time_s - start_gps_s >= elapsed_s, timeout_s=elapsed_s + 10.0)


async def test_a_landing_file_written_while_armed_is_flown_from_the_named_instant_once_the_paused_show_rests(peer):
    show = hover_show()
    elsewhere = SPOT + (3.0, 1.0, 0.0)  # a spot beside the takeoff spot
    landing, data = landing_file(show[len(show) // 2], elsewhere)
    async with SimFleet(1, gcs=peer.address, takeoff=SPOT[None]) as fleet:
        drone = fleet.endpoints[0]
        _, start_gps_s = await prepared_drone(peer, fleet, 0, positions=show, start_in_s=1.0)
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        await elapsed_at_least(fleet, start_gps_s, 6.0)
        await FtpPeer(peer, drone).upload(LANDING_FILE_PATH, data)  # armed and flying: kept
        assert (await command(peer, drone, activate(LANDING_ID, math.nan))).result == MavResult.DENIED  # not paused
        pause_at_s = float(np.float32(6.9))  # as the command carries it
        assert (await command(peer, drone, pause_continue(1, 1, False, pause_at_s))).result == MavResult.ACCEPTED
        rest_s = pause_at_s + PAUSE_RAMP_S
        assert float(np.float32(rest_s)) < rest_s  # the rest instant as float32 falls a hair before the ramp's end
        assert (await command(peer, drone, activate(LANDING_ID + 1, rest_s))).result == MavResult.TEMPORARILY_REJECTED
        assert (await command(peer, drone, activate(LANDING_ID, rest_s - 1.0))).result == MavResult.DENIED  # still ramping
        ack = await command(peer, drone, activate(LANDING_ID, rest_s))  # sent as float32: still at rest
        assert ack.result == MavResult.ACCEPTED and ack.result_param2 == 0
        await stage_of(peer, drone, ShowStage.LANDING, timeout_s=rest_s + 5.0)
        await stage_of(peer, drone, ShowStage.LANDED, timeout_s=(len(landing) * DT) + 10.0)
        record = fleet.recorder.arrays()
    t_s = record["gps_time_s"] - start_gps_s - rest_s
    flown = record["positions"][:, 0].astype(float)
    before = (t_s > -2.0) & (t_s < 0.0)
    assert np.linalg.norm(flown[before] - landing[0], axis=1).max() < ON_PATH_M  # at rest on the landing's start
    during = (t_s >= 0) & (t_s <= (len(landing) - 1) * DT)
    planned = np.stack([np.interp(t_s[during], np.arange(len(landing)) * DT, landing[:, i]) for i in range(3)], axis=1)
    assert np.linalg.norm(flown[during] - planned, axis=1).max() < ON_PATH_M
    assert np.linalg.norm(flown[-1] - elsewhere) < ON_PATH_M  # down where the landing file ends, not below the pause
