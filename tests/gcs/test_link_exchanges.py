"""Parameter and command exchanges with the default retry budget over a link losing 20 % each way."""

from __future__ import annotations

from fleet.mavlink import params as P
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.link import MavlinkLink
from gcs.commands import CommandClient
from gcs.params import ParamClient
from gcs.retry import Backoff
from sitl.faults import faults_from_dict
from sitl.fleet import SimFleet

LOSSY = {"fleet": {"link": {"loss_up": 0.2, "loss_down": 0.2, "latency_s": 0.02, "jitter_s": 0.06}}}
N = 12


def test_the_default_budget_makes_a_lost_exchange_negligible_at_20_percent_loss_each_way():
    round_trip_failure = 1 - 0.8 * 0.8
    attempts = Backoff().max_retries + 1
    exchanges = 100 * 30  # a 100-drone show: a few dozen exchanges per drone
    assert exchanges * round_trip_failure**attempts < 0.01
    assert sum(Backoff().timeouts_s()) < 20.0  # and a drone that is gone is given up within 20 s


async def test_many_parameters_and_a_command_reach_every_drone_at_20_percent_loss_each_way():
    values = {P.SHOW_ORIG_LAT: 473_977_420, P.SHOW_ORIG_LON: 85_455_940, P.SHOW_HEADING: 30.5, P.SHOW_RTK_LOSS: 1}
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(N, gcs=link.local_address, faults=faults_from_dict(LOSSY)) as sim:
            drones = await link.wait_for_drones(N, timeout_s=15.0)
            assert len(drones) == N
            params = await ParamClient(link).set_many_fleet(drones, values)
            assert params.failures == {} and sorted(params.ok) == sorted(drones)
            for vehicle in sim.vehicles:  # what the drones hold, not only what they echoed
                assert {name: vehicle.params[name] for name in values} == values
            start = await ParamClient(link).set_start_time_fleet(drones, 1_400_000_123.456)
            assert start.failures == {}
            assert all(v.params.start_time_gps_s() == 1_400_000_123.456 for v in sim.vehicles)
            command = await CommandClient(link).command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (33, 200_000))
            assert command.ok and sorted(command.accepted) == sorted(drones)
            assert sum(v.shaper.dropped_up + v.shaper.dropped_down for v in sim.vehicles) > 0  # the loss was real


async def test_a_refused_parameter_is_named_and_the_others_still_set():
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(2, gcs=link.local_address) as sim:
            drones = await link.wait_for_drones(2, timeout_s=10.0)
            outcome = await ParamClient(link).set_many_fleet(drones, {P.SHOW_HEADING: 12.0, P.SHOW_CRC: 1234})
            assert outcome.ok == [] and set(outcome.failures) == set(drones)
            assert all("SHOW_CRC read back 0, wanted 1234" == reason for reason in outcome.failures.values())
            assert all(v.params[P.SHOW_HEADING] == 12.0 for v in sim.vehicles)
