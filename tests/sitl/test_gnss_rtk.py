"""The GNSS fix follows RTCM corrections sent in GPS_RTCM_DATA over real UDP."""

import asyncio
from pathlib import Path

import numpy as np
import pytest

from fleet.mavlink.codec import mavlink2
from fleet.mavlink.commands import set_message_interval
from fleet.mavlink.rtcm import RtcmFragmenter, RtcmStreamParser
from sitl.faults import FaultPlan
from sitl.fleet import SimFleet
from sitl.gnss import FixType, GnssConfig, GnssReceiver

CAPTURE = Path(__file__).resolve().parents[1] / "data" / "rtcm" / "pygpsdata-RTCM3.log"
FAST = GnssConfig(float_after_s=0.3, fixed_after_s=1.2, silence_s=0.6)


def capture_frames() -> list[bytes]:
    return [frame.raw for frame in RtcmStreamParser().feed(CAPTURE.read_bytes())]


async def feed_rtcm(peer, drones, frames, period_s=0.05):
    """Send ``frames`` over and over, one frame every ``period_s``, until cancelled."""
    fragmenter = RtcmFragmenter()
    while True:
        for frame in frames:
            for message in fragmenter.messages(frame):
                for drone in drones:
                    peer.send(message, drone)
            await asyncio.sleep(period_s)


def fast_gps(peer, drones):
    for drone in drones:
        peer.send(set_message_interval(0, 1, mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT, 100_000), drone)


async def fix_of(peer, drone, fix, timeout_s):
    return await peer.expect("GPS_RAW_INT", lambda m: m.fix_type == fix, since=peer.mark(), sender=drone, timeout_s=timeout_s)


async def test_valid_rtcm_brings_rtk_float_then_fixed_and_silence_falls_back_to_3d(peer):
    async with SimFleet(1, gcs=peer.address, gnss=FAST) as fleet:
        drone = fleet.endpoints[0]
        fast_gps(peer, [drone])
        feeder = asyncio.create_task(feed_rtcm(peer, [drone], capture_frames()))
        try:
            await fix_of(peer, drone, FixType.RTK_FLOAT, 5.0)
            fixed = await fix_of(peer, drone, FixType.RTK_FIXED, 5.0)
            assert fixed.h_acc <= 20  # mm: centimetre noise at RTK fixed
        finally:
            feeder.cancel()
        await fix_of(peer, drone, FixType.FIX_3D, 5.0)
        assert fleet.vehicles[0].rtcm_parser.good_frames > 0


async def test_rtcm_with_broken_crc_never_gives_an_rtk_fix_and_is_counted(peer):
    broken = []
    for frame in capture_frames():
        damaged = bytearray(frame)
        damaged[len(damaged) // 2] ^= 0x5A
        broken.append(bytes(damaged))
    async with SimFleet(1, gcs=peer.address, gnss=FAST) as fleet:
        drone = fleet.endpoints[0]
        fast_gps(peer, [drone])
        feeder = asyncio.create_task(feed_rtcm(peer, [drone], broken))
        try:
            with pytest.raises(TimeoutError):
                await fix_of(peer, drone, FixType.RTK_FLOAT, 2.0)
        finally:
            feeder.cancel()
        assert fleet.vehicles[0].rtcm_parser.bad_frames > 0
        assert fleet.vehicles[0].rejected > 0


async def test_an_rtk_outage_fault_ignores_corrections_on_that_drone_only(peer):
    plan = FaultPlan(drones={1: {"rtk_outages": [{"start_s": 0.0, "duration_s": 60.0}]}})
    async with SimFleet(2, gcs=peer.address, gnss=FAST, faults=plan) as fleet:
        feeder = asyncio.create_task(feed_rtcm(peer, fleet.endpoints, capture_frames()))
        try:
            await fix_of(peer, fleet.endpoints[0], FixType.RTK_FIXED, 5.0)
            assert fleet.vehicles[1].fix_type == FixType.FIX_3D
        finally:
            feeder.cancel()


def test_the_default_receiver_rides_out_a_lost_replay_period_but_not_a_10_s_outage():
    receiver = GnssReceiver()  # the defaults the rehearsal flies with
    for t_s in np.arange(0.0, 10.0, 2.5):  # a capture replayed every 2.5 s
        receiver.feed_rtcm(t_s)
    assert receiver.fix_type(10.0) == FixType.RTK_FIXED
    # one replay lost: 5 s between corrections is still within the DGNSS timeout
    receiver.feed_rtcm(12.5)
    assert receiver.fix_type(12.5 + receiver.config.silence_s - 0.1) == FixType.RTK_FIXED
    assert (receiver.outages, receiver.longest_gap_s) == (0, 5.0)
    # a 10 s outage loses the fix, and the gap is counted when corrections return
    assert receiver.fix_type(12.5 + 10.0) == FixType.FIX_3D
    receiver.feed_rtcm(22.5)
    assert receiver.outages == 1 and receiver.longest_gap_s == 10.0
    assert receiver.fix_type(22.6) == FixType.FIX_3D  # the fix is earned again from scratch
