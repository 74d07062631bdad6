"""SHOW_ORIG_* / SHOW_HEADING: the drone keeps what the station wrote and refuses to arm when it disagrees with the file."""

import math

from fleet import geo
from fleet.mavlink import params as P
from fleet.mavlink.commands import MavResult, arm_disarm
from fleet.stage import ShowStage
from sitl.fleet import DEFAULT_ORIGIN, SimFleet
from fleet.drone.show_loader import SHOW_PATH
from sitl_helpers import FtpPeer, command, get_param, hop_positions, set_param, show_file_bytes

HEADING_DEG = 30.0
LAT_E7, LON_E7 = geo.deg_to_e7(DEFAULT_ORIGIN[0]), geo.deg_to_e7(DEFAULT_ORIGIN[1])
ALT_M = DEFAULT_ORIGIN[2]


async def arm_result(peer, drone) -> tuple[int, str | None]:
    """The arming result and, when refused, the STATUSTEXT that came with it."""
    mark = peer.mark()
    ack = await command(peer, drone, arm_disarm(1, 1, True))
    if ack.result == MavResult.ACCEPTED:
        assert (await command(peer, drone, arm_disarm(1, 1, False))).result == MavResult.ACCEPTED
        return ack.result, None
    text = await peer.expect("STATUSTEXT", since=mark, timeout_s=1.0)
    return ack.result, text.text


async def test_written_origin_survives_an_upload_and_a_mismatch_refuses_arming_with_a_reason(peer):
    async with SimFleet(1, gcs=peer.address, heading_deg=HEADING_DEG) as fleet:
        drone = fleet.endpoints[0]
        await set_param(peer, drone, P.SHOW_ORIG_LAT, LAT_E7 + 50)  # a stale origin from another show
        data = show_file_bytes(hop_positions((0.0, 0.0, 0.0)), heading_deg=HEADING_DEG)
        await FtpPeer(peer, drone).upload(SHOW_PATH, data)
        assert await get_param(peer, drone, P.SHOW_ORIG_LAT) == LAT_E7 + 50  # kept, not overwritten by the file
        assert await get_param(peer, drone, P.SHOW_ORIG_LON) == LON_E7  # never written: the file's value
        assert await get_param(peer, drone, P.SHOW_HEADING) == HEADING_DEG
        assert await arm_result(peer, drone) == (MavResult.DENIED, "arm: SHOW_ORIG_LAT differs from show file")
        await set_param(peer, drone, P.SHOW_ORIG_LAT, LAT_E7)
        assert (await arm_result(peer, drone))[0] == MavResult.ACCEPTED


async def test_each_frame_parameter_is_checked_within_its_tolerance(peer):
    async with SimFleet(1, gcs=peer.address, heading_deg=HEADING_DEG) as fleet:
        drone = fleet.endpoints[0]
        await FtpPeer(peer, drone).upload(SHOW_PATH, show_file_bytes(hop_positions((0.0, 0.0, 0.0)), heading_deg=HEADING_DEG))
        good = {P.SHOW_ORIG_LAT: LAT_E7, P.SHOW_ORIG_LON: LON_E7, P.SHOW_ORIG_ALT: ALT_M, P.SHOW_HEADING: HEADING_DEG}
        cases = [  # (parameter, value, accepted)
            (P.SHOW_ORIG_LAT, LAT_E7 + 1, True), (P.SHOW_ORIG_LAT, LAT_E7 - 2, False),
            (P.SHOW_ORIG_LON, LON_E7 - 1, True), (P.SHOW_ORIG_LON, LON_E7 + 2, False),
            (P.SHOW_ORIG_ALT, ALT_M + 0.005, True), (P.SHOW_ORIG_ALT, ALT_M - 0.02, False),
            (P.SHOW_HEADING, HEADING_DEG + 0.005, True), (P.SHOW_HEADING, HEADING_DEG + 0.02, False),
            (P.SHOW_HEADING, HEADING_DEG + 360.0, True), (P.SHOW_HEADING, math.nan, False),
        ]  # fmt: skip
        for name, value, accepted in cases:
            for other, right in good.items():
                await set_param(peer, drone, other, value if other == name else right)
            result, text = await arm_result(peer, drone)
            if accepted:
                assert result == MavResult.ACCEPTED, (name, value, text)
            else:
                assert (result, text) == (MavResult.DENIED, f"arm: {name} differs from show file"), (name, value)
        assert fleet.vehicles[0].stage == ShowStage.IDLE


async def test_other_arming_refusals_also_say_why(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        assert await arm_result(peer, fleet.endpoints[0]) == (MavResult.DENIED, "arm: no valid show file")
