"""Retries with ``Backoff.skip_lost_s``: a LOST drone gets the first attempt only and is not waited for,
while the others are served as before; when every drone asked is LOST (the station's own link), all are retried."""

from __future__ import annotations

import time

from fleet.mavlink.codec import mavlink2
from fleet.mavlink.commands import MavCmd
from gcs.commands import CommandClient
from gcs.retry import Backoff
from reliability_kit import commands_reaching, die_in, station

BACKOFF = Backoff(max_retries=8, base_timeout_s=0.2, factor=1.0, max_timeout_s=0.2, skip_lost_s=1.0)
COMMAND, PARAMS = MavCmd.REQUEST_MESSAGE, (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,)  # answered, and harmless


async def test_a_lost_drone_gets_one_attempt_and_the_others_are_still_served():
    async with station(3, rtk=False) as (link, sim, assets):
        drones = sorted(await link.wait_for_drones(3, timeout_s=10.0), key=lambda d: d.sysid)  # sysid k + 1: drone k
        to_dead = commands_reaching(sim.vehicles[1], COMMAND)
        die_in(sim, 1, 0.0)
        await sim.wait_until(lambda s: link.fleet[drones[1]].lost(time.monotonic(), BACKOFF.skip_lost_s), 5.0)
        began_s = time.monotonic()
        outcome = await CommandClient(link, BACKOFF).command_fleet(drones, COMMAND, PARAMS)
        took_s = time.monotonic() - began_s
        assert set(outcome.accepted) == {drones[0], drones[2]} and outcome.silent == [drones[1]], outcome
        assert to_dead == [0]  # the first attempt, no retry
        assert took_s < 3 * BACKOFF.base_timeout_s, took_s  # not waited for (9 attempts would take 1.8 s)

        alone = await CommandClient(link, BACKOFF).command_fleet([drones[1]], COMMAND, PARAMS)
        assert alone.silent == [drones[1]]
        assert to_dead[1:] == list(range(BACKOFF.max_retries + 1))  # every drone asked is LOST: all attempts
