"""Key provisioning: give each drone the show's signing key with SETUP_SIGNING, and confirm it.

MAVLink has no ack for SETUP_SIGNING, so each drone is sent, in one datagram, the SETUP_SIGNING and
a PARAM_REQUEST_READ of ``SHOW_CRC`` signed with the new key; it counts as provisioned once a
PARAM_VALUE signed with the new key comes back. The datagram is repeated to the drones not yet
confirmed (:func:`gcs.retry.request_fleet`), each time with a fresh ``initial_timestamp``, so a
repeat never sets a drone's signing clock back behind frames it has already signed.

The drone accepts the key only while disarmed, and only when it holds no key yet or when the
message is signed with the key it holds (docs/contracts.md). A link that already signs with
another key therefore rotates: the SETUP_SIGNING goes out signed with the old key as well, and the
link then signs with the new one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID, STATION_COMPONENT_ID, STATION_SYSTEM_ID, MavCodec, MAVLinkMessage, mavlink2
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.params import SHOW_CRC, decode_param, param_id_bytes
from fleet.mavlink.signing import KEY_LEN, SigningKeyError, enable_signing, is_signed
from fleet.state import DroneId
from gcs.retry import Backoff, request_fleet

PROVISION_BACKOFF = Backoff(max_retries=12, base_timeout_s=0.3, factor=1.5, max_timeout_s=2.0)
"""Provisioning is done once, on the bench: generous retries (13 attempts, about 20 s at worst)."""


@dataclass
class ProvisionOutcome:
    """Drones confirmed to sign with the new key, and a one-line reason for each that is not."""

    provisioned: list[DroneId] = field(default_factory=list)
    failures: dict[DroneId, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.failures


async def provision_fleet(
    link: MavlinkLink, drones: Iterable[DroneId], key: bytes, backoff: Backoff = PROVISION_BACKOFF
) -> ProvisionOutcome:
    """Provision ``key`` to every drone in ``drones`` and confirm each by a reply signed with it.

    Afterwards ``link`` signs with ``key`` (it is switched to it if it signed with nothing or with
    another key); whether it still hears unsigned frames is left to ``link.accept_unsigned``.
    """
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"a signing key must be {KEY_LEN} bytes, got {len(key)}")
    key = bytes(key)
    old_key_codec = None
    if link.signing_key not in (None, key):
        old_key_codec = MavCodec(STATION_SYSTEM_ID, STATION_COMPONENT_ID)
        enable_signing(old_key_codec.mav, link.signing_key)
    if link.signing_key != key:
        link.set_signing(key)
    codec = link.codec
    confirm_id = param_id_bytes(SHOW_CRC)

    def make_request(drone: DroneId, attempt: int) -> bytes:
        timestamp = link.fresh_signing_timestamp()
        setup = mavlink2.MAVLink_setup_signing_message(drone.sysid, AUTOPILOT_COMPONENT_ID, list(key), timestamp)
        frames = [codec.encode(setup)]
        if old_key_codec is not None:
            old_key_codec.mav.signing.timestamp = timestamp
            frames.insert(0, old_key_codec.encode(setup))
        confirm = link.mav.param_request_read_encode(drone.sysid, AUTOPILOT_COMPONENT_ID, confirm_id, -1)
        frames.append(codec.encode(confirm))
        return b"".join(frames)

    def read_reply(drone: DroneId, message: MAVLinkMessage) -> bool | None:
        return True if is_signed(message) and decode_param(message)[0] == SHOW_CRC else None

    confirmed, silent = await request_fleet(link, drones, make_request, {"PARAM_VALUE"}, read_reply, backoff)
    attempts = backoff.max_retries + 1
    return ProvisionOutcome(
        provisioned=list(confirmed),
        failures={
            drone: f"no reply signed with the new key after {attempts} SETUP_SIGNING attempts (armed, or holding another key?)"
            for drone in silent
        },
    )
