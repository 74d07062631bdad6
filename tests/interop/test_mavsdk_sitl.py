"""MAVSDK 4 (its bundled C++ library) as an independent ground station against one simulated drone.

Each test makes one MAVSDK instance; keep this file at 16 or fewer (MAVSDK can crash at exit beyond).
"""

from __future__ import annotations

import asyncio
import base64
from pathlib import Path

import numpy as np
import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.ftp import FtpAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.rtk import RtkAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.rtk import RtcmData
from mavsdk.plugins.telemetry import FixType

from fleet.mavlink import params as P
from fleet.mavlink.ftp import mavftp_crc32
from fleet.mavlink.rtcm import RtcmStreamParser
from sitl.fleet import SimFleet
from sitl.gnss import GnssConfig
from fleet.drone.show_loader import SHOW_PATH

from sitl_helpers import hop_positions, show_file_bytes

RTCM_CAPTURE = Path(__file__).resolve().parents[1] / "data" / "rtcm" / "pygpsdata-RTCM3.log"
FAST_RTK = GnssConfig(float_after_s=0.3, fixed_after_s=1.0, silence_s=2.0)
DISCOVERY_TIMEOUT_S = 10.0


@pytest.fixture
async def drone():
    """(fleet, MAVSDK system) for one simulated drone, MAVSDK sending to the drone's port."""
    async with SimFleet(1, gcs=("127.0.0.1", 9), gnss=FAST_RTK) as fleet:  # port 9: discard; MAVSDK is a peer
        port = fleet.endpoints[0][1]
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
            await sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
            system = await sdk.first_autopilot(timeout_s=DISCOVERY_TIMEOUT_S)
            assert system is not None, "MAVSDK did not discover the simulated drone"
            yield fleet, system


async def first(generator, timeout_s: float = 5.0, predicate=lambda item: True):
    async with asyncio.timeout(timeout_s):
        async for item in generator:
            if predicate(item):
                return item


async def test_discovery_position_battery_and_gps_info(drone):
    fleet, system = drone
    assert await system.get_system_id() == 1
    telemetry = TelemetryAsync(system)
    position = await first(telemetry.subscribe_position())
    lat0, lon0, alt0 = fleet.origin
    assert abs(position.latitude_deg - lat0) < 1e-4 and abs(position.longitude_deg - lon0) < 1e-4
    assert abs(position.absolute_altitude_m - alt0) < 10.0
    battery = await first(telemetry.subscribe_battery())
    assert 90.0 <= battery.remaining_percent <= 100.0 and battery.voltage_v > 14.0
    gps = await first(telemetry.subscribe_gps_info())
    assert gps.fix_type == FixType.FIX_3D and gps.num_satellites > 5


async def test_gps_info_reaches_rtk_fixed_while_mavsdk_sends_real_rtcm(drone):
    fleet, system = drone
    frames = [frame.raw for frame in RtcmStreamParser().feed(RTCM_CAPTURE.read_bytes())]
    rtk = RtkAsync(system)

    async def feed():
        while True:
            for frame in frames:
                if len(frame) <= 720:  # one GPS_RTCM_DATA sequence; MAVSDK cannot carry more
                    await rtk.send_rtcm_data(RtcmData(base64.b64encode(frame).decode()))
                await asyncio.sleep(0.05)

    feeder = asyncio.create_task(feed())
    try:
        gps = await first(TelemetryAsync(system).subscribe_gps_info(), 10.0, lambda g: g.fix_type == FixType.RTK_FIXED)
        assert gps.fix_type == FixType.RTK_FIXED
    finally:
        feeder.cancel()
    assert fleet.vehicles[0].rtcm_parser.good_frames > 0 and fleet.vehicles[0].rtcm_parser.bad_frames == 0


async def test_param_set_and_get_int_and_float(drone):
    fleet, system = drone
    param = ParamAsync(system)
    assert await param.get_param_int(P.SHOW_AUTH) == 0
    await param.set_param_int(P.SHOW_AUTH, 1)
    assert await param.get_param_int(P.SHOW_AUTH) == 1
    start_s = 1_420_000_123  # above 2**24: exact only with byte-wise encoding
    await param.set_param_int(P.SHOW_START_S, start_s)
    assert fleet.vehicles[0].params[P.SHOW_START_S] == start_s
    await param.set_param_float(P.SHOW_HEADING, 37.5)
    assert await param.get_param_float(P.SHOW_HEADING) == 37.5


async def test_ftp_upload_is_byte_identical_and_the_crc_agrees_then_action_arms_and_disarms(drone, tmp_path):
    fleet, system = drone
    data = show_file_bytes(hop_positions(fleet.takeoff_show[0]))
    local = tmp_path / Path(SHOW_PATH).name
    local.write_bytes(data)
    ftp = FtpAsync(system)
    action = ActionAsync(system)
    with pytest.raises(Exception, match="DENIED"):  # no show on board yet
        await action.arm()
    async with asyncio.timeout(20.0):
        async for _result, _progress in ftp.upload(str(local), str(Path(SHOW_PATH).parent)):
            pass
    vehicle = fleet.vehicles[0]
    assert bytes(vehicle.ftp.files[SHOW_PATH]) == data
    assert await ftp.are_files_identical(str(local), SHOW_PATH)
    assert vehicle.params[P.SHOW_CRC] == mavftp_crc32(data)
    await action.arm()
    telemetry = TelemetryAsync(system)
    assert await first(telemetry.subscribe_armed(), 5.0, lambda armed: armed)
    await action.disarm()
    assert await first(telemetry.subscribe_armed(), 5.0, lambda armed: not armed) is False
    assert np.all(vehicle.position == fleet.world.physics.home[0])  # it never left the ground
