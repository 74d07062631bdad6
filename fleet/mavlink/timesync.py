"""TIMESYNC (message 111) with the target fields that common.xml later added as extensions.

pymavlink 2.4.50's dialect predates TIMESYNC's ``target_system``/``target_component``, so the
message is packed and read here with its whole payload (:data:`TIMESYNC_PAYLOAD`). A request has
``tc1 = 0``; the answer echoes ``ts1`` unchanged, carries the responder's clock in ``tc1`` (ns) and
is addressed to the requester (https://mavlink.io/en/services/timesync.html). ArduPilot and PX4
both answer it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from fleet.mavlink.codec import MavCodec, MAVLinkMessage, mavlink2

TIMESYNC_PAYLOAD = struct.Struct("<qqBB")
"""tc1 int64 ns, ts1 int64 ns, target_system uint8, target_component uint8 (the last two are extensions)."""


@dataclass(frozen=True, slots=True)
class Timesync:
    """One TIMESYNC: a request (``tc1_ns == 0``) or an answer to one."""

    tc1_ns: int
    ts1_ns: int
    target_system: int = 0
    target_component: int = 0

    @property
    def is_request(self) -> bool:
        return self.tc1_ns == 0

    def answer(self, clock_ns: int, requester_system: int, requester_component: int) -> Timesync:
        """The answer to this request: ``ts1`` echoed, ``clock_ns`` (> 0) in ``tc1``, addressed to the requester."""
        return Timesync(max(clock_ns, 1), self.ts1_ns, requester_system, requester_component)

    def encode(self, codec: MavCodec) -> bytes:
        """One frame from ``codec`` (signed when it signs), the target fields included."""
        payload = TIMESYNC_PAYLOAD.pack(self.tc1_ns, self.ts1_ns, self.target_system, self.target_component)
        return codec.encode(mavlink2.MAVLink_timesync_message(self.tc1_ns, self.ts1_ns), payload)

    @classmethod
    def decode(cls, message: MAVLinkMessage) -> Timesync:
        """A received TIMESYNC; the targets are 0 when the sender left them out (an older dialect)."""
        frame = bytes(message.get_msgbuf())
        header_len = 10 if frame[0] == mavlink2.PROTOCOL_MARKER_V2 else 6
        payload = frame[header_len : header_len + frame[1]].ljust(TIMESYNC_PAYLOAD.size, b"\0")
        return cls(*TIMESYNC_PAYLOAD.unpack(payload[: TIMESYNC_PAYLOAD.size]))
