"""SETUP_SIGNING on the simulated drone (docs/contracts.md, "Key provisioning and reboots"), from a raw pymavlink peer."""

import pytest

from fleet.mavlink.codec import RejectReason, make_mavlink, mavlink2
from fleet.mavlink.commands import MavResult, arm_disarm, request_message
from fleet.mavlink.signing import enable_signing, is_signed, timestamp_now
from fleet.stage import ShowStage
from sitl.fleet import SimFleet
from fleet.drone.show_loader import SHOW_PATH
from sitl_helpers import FtpPeer, command, hop_positions, show_file_bytes

KEY = bytes(range(32))
NEW_KEY = bytes(range(100, 132))
AUTOPILOT_VERSION = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION


def setup_signing(key: bytes, timestamp: int | None = None):
    return mavlink2.MAVLink_setup_signing_message(1, 1, list(key), timestamp_now() if timestamp is None else timestamp)


def signer(key: bytes | None):
    """A station-side codec object (255/190) that signs with ``key`` (unsigned when None)."""
    mav = make_mavlink(255, 190)
    if key is not None:
        enable_signing(mav, key)
    return mav


def bad_signatures(fleet) -> int:
    return fleet.vehicles[0].codec.rejects[RejectReason.BAD_SIGNATURE]


async def ignored(peer, fleet, message, mav) -> None:
    """Send ``message`` packed by ``mav``; assert the drone counts it as bad_signature and does not act on it."""
    before, mark = bad_signatures(fleet), peer.mark()
    peer.send_raw(bytes(message.pack(mav)), fleet.endpoints[0])
    await fleet.wait_until(lambda f: bad_signatures(f) > before, 2.0)
    with pytest.raises(TimeoutError):
        await peer.expect("COMMAND_ACK", since=mark, timeout_s=0.3)


async def answered(peer, fleet, mav):
    """The COMMAND_ACK to a REQUEST_MESSAGE packed by ``mav``."""
    mark = peer.mark()
    peer.send_raw(bytes(request_message(1, 1, AUTOPILOT_VERSION).pack(mav)), fleet.endpoints[0])
    return await peer.expect("COMMAND_ACK", since=mark, timeout_s=2.0)


def signed_on_the_wire(message) -> bool:
    return bool(message._header.incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED)


async def test_a_keyless_drone_takes_a_key_over_the_setup_link_then_signs_and_verifies_with_it(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        assert not signed_on_the_wire(await answered(peer, fleet, peer.mav))
        peer.send(setup_signing(KEY), fleet.endpoints[0])  # unsigned: the trusted setup link
        await fleet.wait_until(lambda f: f.vehicles[0].holds_key, 2.0)
        await ignored(peer, fleet, request_message(1, 1, AUTOPILOT_VERSION), signer(None))
        await ignored(peer, fleet, request_message(1, 1, AUTOPILOT_VERSION), signer(NEW_KEY))
        enable_signing(peer.mav, KEY)  # the peer now also drops whatever is not signed with KEY
        ack = await answered(peer, fleet, peer.mav)
        assert ack.result == MavResult.ACCEPTED and is_signed(ack)
        heartbeat = await peer.expect("HEARTBEAT", since=peer.mark(), timeout_s=2.0)
        assert is_signed(heartbeat)


async def test_a_keyed_drone_refuses_an_unsigned_or_self_signed_rekey(peer):
    async with SimFleet(1, gcs=peer.address, signing_key=KEY) as fleet:
        await ignored(peer, fleet, setup_signing(NEW_KEY), signer(None))
        await ignored(peer, fleet, setup_signing(NEW_KEY), signer(NEW_KEY))  # an attacker signing with its own key
        await ignored(peer, fleet, setup_signing(bytes(32), 0), signer(None))  # nor may anyone remove it unsigned
        await ignored(peer, fleet, request_message(1, 1, AUTOPILOT_VERSION), signer(NEW_KEY))
        enable_signing(peer.mav, KEY)
        assert is_signed(await answered(peer, fleet, peer.mav))


async def test_a_rekey_signed_with_the_old_key_rotates_it_and_a_signed_zero_key_removes_it(peer):
    async with SimFleet(1, gcs=peer.address, signing_key=KEY) as fleet:
        old = signer(KEY)
        peer.send_raw(bytes(setup_signing(NEW_KEY).pack(old)), fleet.endpoints[0])
        await fleet.wait_until(lambda f: f.vehicles[0].codec.mav.signing.secret_key == NEW_KEY, 2.0)
        await ignored(peer, fleet, request_message(1, 1, AUTOPILOT_VERSION), old)
        enable_signing(peer.mav, NEW_KEY)
        ack = await answered(peer, fleet, peer.mav)
        assert is_signed(ack) and ack.result == MavResult.ACCEPTED
        peer.send(setup_signing(bytes(32), 0), fleet.endpoints[0])  # signed with NEW_KEY: removes the key
        await fleet.wait_until(lambda f: not f.vehicles[0].holds_key, 2.0)
        plain = make_mavlink(255, 190)
        peer.codec.mav = peer.mav = plain  # a keyless peer again
        ack = await answered(peer, fleet, plain)
        assert ack.result == MavResult.ACCEPTED and not signed_on_the_wire(ack)


async def test_setup_signing_is_refused_while_armed_and_accepted_once_disarmed(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        await FtpPeer(peer, drone).upload(SHOW_PATH, show_file_bytes(hop_positions(fleet.takeoff_show[0])))
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        assert fleet.vehicles[0].armed and fleet.vehicles[0].stage == ShowStage.IDLE
        await ignored(peer, fleet, setup_signing(KEY), peer.mav)
        assert not fleet.vehicles[0].holds_key
        assert not signed_on_the_wire(await answered(peer, fleet, peer.mav))
        assert (await command(peer, drone, arm_disarm(1, 1, False))).result == MavResult.ACCEPTED
        peer.send(setup_signing(KEY), drone)
        await fleet.wait_until(lambda f: f.vehicles[0].holds_key, 2.0)
