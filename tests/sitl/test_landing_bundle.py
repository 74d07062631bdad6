"""The landing bundle on a simulated drone, over real UDP: written with the show to /show/landings.bin, one of
its landings is flown when ACTIVATE_LANDING names it (no landing file written then); a damaged bundle, or a
damaged landing in a sound bundle, is refused (counted, one log line) and never flown."""

import logging
import struct

import numpy as np
import pytest

from fleet import showfile
from fleet.landing_bundle import ENTRY, HEADER, BundleError, LandingBundle, encode_bundle
from fleet.mavlink.commands import LANDING_BUNDLE_PATH, MavResult, arm_disarm, pause_continue
from fleet.show_clock import PAUSE_RAMP_S
from fleet.stage import ShowStage
from sitl.fleet import SimFleet
from sitl_helpers import FtpPeer, command
from test_landing_file import LANDING_ID, ON_PATH_M, activate, elapsed_at_least, hover_show, landing_file
from test_show_flight import SPOT, prepared_drone, stage_of

SHOW_ID = 4242  # sitl_helpers.show_file_bytes'
OTHER_ID = 0x0BAD0BAD


def bundle_of_two(show: np.ndarray) -> tuple[np.ndarray, bytes]:
    """A bundle of the hover show holding the landing from its hover (LANDING_ID) and another one."""
    landing, data = landing_file(show[len(show) // 2], SPOT + (3.0, 1.0, 0.0))
    _, other = landing_file(show[len(show) // 2], SPOT + (-3.0, 0.0, 0.0))
    other = showfile.with_integrity_crc(other[:16] + struct.pack("<I", OTHER_ID) + other[20:])  # header show id 16..19
    return landing, encode_bundle(SHOW_ID, {OTHER_ID: other, LANDING_ID: data})


def damaged_landing(bundle: bytes) -> bytes:
    """``bundle`` with a byte of LANDING_ID's file flipped and the bundle's CRC made good again."""
    index = LandingBundle.decode(bundle).index
    offset, length = index[LANDING_ID]
    body = bytearray(bundle)
    body[offset + length // 2] ^= 0xFF
    return showfile.with_integrity_crc(bytes(body))


def test_the_bundle_format_is_refused_when_damaged_and_reads_each_landing_back():
    files = {7: b"seven", 0x80000001: b"another file"}
    data = encode_bundle(SHOW_ID, files)
    bundle = LandingBundle.decode(data)
    assert bundle.show_id == SHOW_ID and bundle.file(7) == b"seven" and bundle.file(0x80000001) == b"another file"
    assert bundle.file(8) is None
    assert len(data) == HEADER.size + 2 * ENTRY.size + len(b"seven") + len(b"another file")
    for bad, reason in [(data[:-1], "CRC32"), (data[:10], "truncated"), (b"XXXX" + data[4:], "magic"),
                        (data[:4] + b"\x02\x00" + data[6:], "version"), (data[:40] + b"!" + data[41:], "CRC32")]:
        with pytest.raises(BundleError, match=reason):
            LandingBundle.decode(bad)


async def fly_to_rest(peer, fleet, bundle: bytes) -> tuple[float, float]:
    """Upload the hover show and ``bundle``, arm, start, pause at 6.9 s; (GPS start, rest instant s)."""
    drone = fleet.endpoints[0]
    _, start_gps_s = await prepared_drone(peer, fleet, 0, positions=hover_show(), start_in_s=1.0)
    await FtpPeer(peer, drone).upload(LANDING_BUNDLE_PATH, bundle)
    assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
    await elapsed_at_least(fleet, start_gps_s, 6.0)
    pause_at_s = float(np.float32(6.9))
    assert (await command(peer, drone, pause_continue(1, 1, False, pause_at_s))).result == MavResult.ACCEPTED
    return start_gps_s, pause_at_s + PAUSE_RAMP_S


async def test_a_landing_of_the_bundle_is_flown_without_a_landing_file_when_activation_names_it(peer):
    show = hover_show()
    landing, bundle = bundle_of_two(show)
    async with SimFleet(1, gcs=peer.address, takeoff=SPOT[None]) as fleet:
        drone = fleet.endpoints[0]
        start_gps_s, rest_s = await fly_to_rest(peer, fleet, bundle)
        assert fleet.vehicles[0].bundle is not None and fleet.vehicles[0].landing is None  # nothing decoded yet
        assert (await command(peer, drone, activate(LANDING_ID + 1, rest_s))).result == MavResult.TEMPORARILY_REJECTED
        ack = await command(peer, drone, activate(LANDING_ID, rest_s))
        assert ack.result == MavResult.ACCEPTED and ack.result_param2 == 0
        await stage_of(peer, drone, ShowStage.LANDING, timeout_s=rest_s + 5.0)
        await stage_of(peer, drone, ShowStage.LANDED, timeout_s=(len(landing) * 0.04) + 10.0)
        record = fleet.recorder.arrays()
        assert fleet.vehicles[0].bundle_refusals == 0
    flown = record["positions"][:, 0].astype(float)
    assert np.linalg.norm(flown[-1] - landing[-1]) < ON_PATH_M  # down where the bundle's landing ends
    t_s = record["gps_time_s"] - start_gps_s - rest_s
    during = (t_s >= 0) & (t_s <= (len(landing) - 1) * 0.04)
    planned = np.stack([np.interp(t_s[during], np.arange(len(landing)) * 0.04, landing[:, i]) for i in range(3)], axis=1)
    assert np.linalg.norm(flown[during] - planned, axis=1).max() < ON_PATH_M


async def test_a_damaged_bundle_or_landing_in_it_is_refused_counted_once_and_never_flown(peer, caplog):
    show = hover_show()
    _, bundle = bundle_of_two(show)
    corrupt = bundle[:-3] + bytes([bundle[-3] ^ 0x55]) + bundle[-2:]  # the bundle's own CRC32 catches it
    async with SimFleet(1, gcs=peer.address, takeoff=SPOT[None]) as fleet:
        drone, vehicle = fleet.endpoints[0], fleet.vehicles[0]
        with caplog.at_level(logging.WARNING, logger="fleet.drone.core"):
            start_gps_s, rest_s = await fly_to_rest(peer, fleet, corrupt)
            assert vehicle.bundle is None and vehicle.bundle_refusals == 1
            assert (await command(peer, drone, activate(LANDING_ID, rest_s))).result == MavResult.TEMPORARILY_REJECTED
            await FtpPeer(peer, drone).upload(LANDING_BUNDLE_PATH, damaged_landing(bundle))  # sound as a whole
            assert vehicle.bundle is not None and vehicle.bundle_refusals == 1
            for _ in range(2):  # the retry is refused too, and counted and said once
                assert (await command(peer, drone, activate(LANDING_ID, rest_s))).result == MavResult.TEMPORARILY_REJECTED
        await elapsed_at_least(fleet, start_gps_s, rest_s + 1.0)
        assert vehicle.bundle_refusals == 2 and vehicle.stage == ShowStage.HOLD and vehicle.landing is None
    refusals = [r.getMessage() for r in caplog.records if "refused" in r.getMessage()]
    assert len(refusals) == 2 and "landing bundle refused" in refusals[0], refusals
    assert any(f"{LANDING_ID:#010x}" in line and "CRC" in line for line in refusals[1:]), refusals
