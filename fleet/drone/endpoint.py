"""The drone-side core (``fleet.drone.core``) behind a MAVLink 2 endpoint on its own UDP port.

It streams telemetry to the ground station (and to every peer that talked to it recently) and
answers commands, parameters, MAVFTP, RTCM corrections, signing set-up and TIMESYNC: the droneshow
protocol (docs/protocol.md). The simulated drone (``sitl.vehicle``) and the onboard agent are this
endpoint on different autopilots; the station cannot tell them apart.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable

from fleet import gpstime
from fleet.drone import telemetry
from fleet.drone.autopilot import Autopilot
from fleet.drone.core import DroneCore
from fleet.drone.ftp_server import FtpServer
from fleet.drone.show_loader import SHOW_PATH
from fleet.drone.streams import StreamScheduler
from fleet.mavlink import params as P
from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID, MAVLinkMessage, MavCodec, RejectReason, mavlink2
from fleet.mavlink.commands import (
    ARM_FORCE_MAGIC, LANDING_BUNDLE_PATH, LANDING_FILE_PATH, CommandRequest, MavCmd, MavResult, activation_of, command_ack,
)
from fleet.mavlink.rtcm import RtcmReassembler, RtcmStreamParser
from fleet.mavlink.signing import KEY_LEN, enable_signing, is_signed, timestamp_now
from fleet.mavlink.timesync import Timesync
from fleet.stage import ShowStage

log = logging.getLogger(__name__)

Address = tuple[str, int]

PEER_MEMORY_S = 10.0  # a peer that has been silent this long gets no more telemetry
SIGNING_CLOCK_SYNC_S = 1.0  # how often the outgoing signing timestamp is moved up to the GNSS clock
MAX_PEERS = 8


class DroneEndpoint(DroneCore, asyncio.DatagramProtocol):
    """Drone ``number`` of the show on ``autopilot``, with system id ``number % 250 + 1``; telemetry goes to ``gcs``.

    ``streams`` holds its telemetry deadlines in row ``stream_row`` (a simulated fleet shares one
    scheduler among its drones); ``signing_key`` turns MAVLink 2 signing on.
    """

    def __init__(
        self, autopilot: Autopilot, number: int, gcs: Address, streams: StreamScheduler, stream_row: int = 0,
        signing_key: bytes | None = None,
    ) -> None:  # fmt: skip
        super().__init__(autopilot, number)
        self.gcs = gcs
        self.streams = streams
        self.stream_row = stream_row
        self.system_id = self.number % 250 + 1
        self.codec = MavCodec(self.system_id, AUTOPILOT_COMPONENT_ID)
        if signing_key is not None:
            # unsigned, wrongly signed and replayed frames are then rejected (and counted) by the codec
            enable_signing(self.codec.mav, signing_key)
        self.transport: asyncio.DatagramTransport | None = None
        self.port = 0
        self.rtcm_reassembler = RtcmReassembler()
        self.rtcm_parser = RtcmStreamParser()
        self.ftp = FtpServer(on_write_closed=self._file_written)
        self._peers: dict[Address, float] = {}  # who talked to us, and when (monotonic s)
        self._targets: tuple[Address, ...] = (gcs,)
        self._targets_expiry_s = 0.0
        self._boot_s = self.now()  # loop time of the last boot
        self._signing_sync_due_gps_s = 0.0
        self.unusable = 0  # well-formed messages whose field values could not be used
        self._handlers: dict[str, Callable[[MAVLinkMessage, Address], None]] = {
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "GPS_RTCM_DATA": self._on_rtcm,
            "SETUP_SIGNING": self._on_setup_signing,
            "TIMESYNC": self._on_timesync,
        }

    @staticmethod
    def now() -> float:
        """The event loop's clock (s): boot time, telemetry deadlines."""
        return asyncio.get_running_loop().time()

    @property
    def silent(self) -> bool:
        """Neither hearing nor sending anything (a simulated drone that died or is rebooting)."""
        return False

    @property
    def rejected(self) -> int:
        """Rejected pieces of datagrams (bad CRC or signature, malformed), unusable messages, FTP payloads, RTCM frames."""
        return self.codec.rejected + self.unusable + self.ftp.malformed + self.rtcm_parser.bad_frames

    @property
    def time_boot_ms(self) -> int:
        return int((self.now() - self._boot_s) * 1000)

    def reboot(self, silent_for_s: float = 0.0) -> None:
        """The core's reboot (``DroneCore.reboot``), and the link's: sessions, peers and rates forgotten.

        It boots from the stored show file (a half-written one is refused: SHOW_CRC 0) and landing bundle.
        ``time_boot_ms`` restarts from 0 ``silent_for_s`` from now; the key and signing timestamps persist.
        """
        super().reboot()
        self._boot_s = self.now() + silent_for_s
        self.ftp.reset_sessions()
        for path, load in ((SHOW_PATH, self.load_show), (LANDING_BUNDLE_PATH, self.load_landing_bundle)):
            stored = self.ftp.files.get(path)
            if stored is not None:
                load(bytes(stored))
        self.rtcm_reassembler = RtcmReassembler()
        self._peers.clear()
        self._targets_expiry_s = 0.0
        self.streams.reset(self.stream_row, self._boot_s)

    def _signing_clock(self) -> int:
        """The signing timestamp (10 us since 2015) of the drone's GNSS clock now."""
        return timestamp_now(gpstime.gps_to_unix(self.gps_time_s))

    # ---- asyncio protocol ---------------------------------------------------------------------
    def connection_made(self, transport) -> None:
        self.transport = transport
        self.port = transport.get_extra_info("sockname")[1]

    def datagram_received(self, data: bytes, addr: Address) -> None:
        if not self.silent:
            self._handle_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        log.debug("drone %d: socket error %s", self.number, exc)

    def _handle_datagram(self, data: bytes, addr: Address) -> None:
        if self.silent:
            return
        for message in self.codec.parse_datagram(data):
            if addr not in self._peers:
                self._targets_expiry_s = 0.0  # a new peer gets telemetry from the next message on
            self._peers[addr] = time.monotonic()
            if len(self._peers) > MAX_PEERS:
                del self._peers[min(self._peers, key=self._peers.get)]
            handler = self._handlers.get(message.get_type())
            if handler is None:
                continue
            try:
                handler(message, addr)
            except (ValueError, TypeError, OverflowError, IndexError) as exc:  # hostile field values (NaN, out of range)
                self.unusable += 1
                log.warning("drone %d %s: unusable %s: %s", self.number, self.stage.name, message.get_type(), exc)

    def send(self, message: MAVLinkMessage, to: Address | None = None, payload: bytes | None = None) -> None:
        """Encode ``message`` once and send it to ``to``, or to the ground station and recent peers."""
        self.send_frame(self.codec.encode(message, payload) if payload is None else payload, to)

    def send_frame(self, frame: bytes, to: Address | None = None) -> None:
        if self.transport is None or self.silent or self.transport.is_closing():
            return
        for address in (to,) if to is not None else self._stream_targets():
            self._transmit(frame, address)

    def _transmit(self, frame: bytes, address: Address) -> None:
        """Put one frame on the wire (the simulated drone sends it through its link faults instead)."""
        self.transport.sendto(frame, address)

    def _stream_targets(self) -> tuple[Address, ...]:
        """The ground station and every peer heard from in the last PEER_MEMORY_S (refreshed each second)."""
        now = time.monotonic()
        if now >= self._targets_expiry_s:
            self._peers = {a: seen for a, seen in self._peers.items() if now - seen <= PEER_MEMORY_S}
            self._targets = (self.gcs, *(a for a in self._peers if a != self.gcs))
            self._targets_expiry_s = now + 1.0
        return self._targets

    def send_stream(self, msg_id: int) -> None:
        if self.silent:
            return
        if self.codec.mav.signing.sign_outgoing:
            self._keep_signing_clock_up()
        self.send(telemetry.BUILDERS[msg_id](self))

    def _keep_signing_clock_up(self) -> None:
        """Once a second (``SIGNING_CLOCK_SYNC_S``), move the outgoing signing timestamp up to the GNSS clock.

        pymavlink adds only 10 us per signed frame, so without this the drone's timestamps would
        fall behind real time by most of a second per second, and a station started later (which
        refuses a new stream more than a minute behind its clock) would drop everything it sends.
        ArduPilot likewise moves its signing timestamp up to GPS time.
        """
        if self.gps_time_s < self._signing_sync_due_gps_s:
            return
        self._signing_sync_due_gps_s = self.gps_time_s + SIGNING_CLOCK_SYNC_S
        signing = self.codec.mav.signing
        signing.timestamp = max(signing.timestamp, self._signing_clock())

    def _for_me(self, message: MAVLinkMessage) -> bool:
        target = getattr(message, "target_system", 0)
        if target not in (0, self.system_id):
            return False
        component = getattr(message, "target_component", 0)
        return component in (0, AUTOPILOT_COMPONENT_ID)

    # ---- commands -----------------------------------------------------------------------------
    def _on_command(self, m: MAVLinkMessage, addr: Address) -> None:
        if not self._for_me(m):
            return
        request = CommandRequest.from_message(m)
        handler = {
            MavCmd.COMPONENT_ARM_DISARM: self._cmd_arm,
            MavCmd.NAV_TAKEOFF: lambda p: (self.request_takeoff(p[6]), None),
            MavCmd.NAV_LAND: lambda p: (self.request_land(), None),
            MavCmd.NAV_RETURN_TO_LAUNCH: lambda p: (self.request_rtl(), None),
            MavCmd.DO_SET_MODE: self._cmd_set_mode,
            MavCmd.DO_PAUSE_CONTINUE: self._cmd_pause,
            MavCmd.ACTIVATE_LANDING: self._cmd_activate_landing,
            MavCmd.SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            MavCmd.GET_MESSAGE_INTERVAL: lambda p: self._answer_interval(p[0]),
            MavCmd.REQUEST_MESSAGE: self._cmd_request_message,
            MavCmd.REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._cmd_reboot,
        }.get(request.command)
        result, after, *detail = (MavResult.UNSUPPORTED, None) if handler is None else handler(request.params)
        ack = command_ack(request, result, requester_system=m.get_srcSystem(), requester_component=m.get_srcComponent(),
                          result_param2=detail[0] if detail else 0)  # a handler may add the ack's result_param2
        self.send(ack, addr)
        if after is not None:
            after(addr)

    def _cmd_arm(self, p):
        """Arm or disarm; a refused arming also goes out as a STATUSTEXT with its reason, before the ack."""
        result, reason = self.request_arm(p[0] >= 0.5, p[1] == ARM_FORCE_MAGIC)
        if reason is not None:
            self.send(telemetry.statustext(reason))
        return result, None

    def _cmd_set_mode(self, p):
        if _whole(p[1]) != ShowStage.HOLD:
            return MavResult.UNSUPPORTED, None
        return self.request_hold(), None

    def _cmd_pause(self, p):
        """DO_PAUSE_CONTINUE: param1 0 pauses, 1 continues the show's time from elapsed param2 (s);
        the ack's result_param2 is how late the drone applied it (ms)."""
        resume = _whole(p[0])
        if resume not in (0, 1):
            return MavResult.DENIED, None
        result, late_ms = self.request_pause(resume == 1, p[1])
        return result, None, late_ms

    def _cmd_activate_landing(self, p):
        """ACTIVATE_LANDING: fly the landing file (``fleet.mavlink.commands.activation_of``); the ack's
        result_param2 is how late it applies (ms)."""
        activation = activation_of(p)
        if activation is None:
            return MavResult.DENIED, None
        result, late_ms = self.request_landing(*activation)
        return result, None, late_ms

    def _cmd_reboot(self, p):
        """param1 = 1 reboots the autopilot, after the ack; refused while armed or in the air."""
        if _whole(p[0]) != 1:
            return MavResult.UNSUPPORTED, None
        if self.armed or self.airborne:
            return MavResult.TEMPORARILY_REJECTED, None
        return MavResult.ACCEPTED, lambda addr: self.reboot()

    def _cmd_message_interval(self, p):
        msg_id, interval_us = _whole(p[0]), _whole(p[1])
        if msg_id is None or interval_us is None or not self.streams.set_interval(self.stream_row, msg_id, interval_us, self.now()):
            return MavResult.DENIED, None
        return MavResult.ACCEPTED, None

    def _answer_interval(self, stream_param: float):
        """MESSAGE_INTERVAL for one stream, after the ack (GET_MESSAGE_INTERVAL, or REQUEST_MESSAGE(244, id))."""
        stream = _whole(stream_param)
        if stream is None or not 0 <= stream <= 0xFFFF:  # MESSAGE_INTERVAL.message_id is a uint16
            return MavResult.DENIED, None
        interval = self.streams.interval_us(self.stream_row, stream)
        return MavResult.ACCEPTED, lambda addr: self.send(mavlink2.MAVLink_message_interval_message(stream, interval), addr)

    def _cmd_request_message(self, p):
        msg_id = _whole(p[0])
        if msg_id == mavlink2.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return self._answer_interval(p[1])
        if msg_id not in telemetry.BUILDERS:
            return MavResult.DENIED, None
        return MavResult.ACCEPTED, lambda addr: self.send(telemetry.BUILDERS[msg_id](self), addr)

    def _cmd_request_capabilities(self, p):
        return MavResult.ACCEPTED, lambda addr: self.send(telemetry.autopilot_version(self), addr)

    # ---- parameters ---------------------------------------------------------------------------
    def _param_frame(self, index: int) -> bytes:
        spec = self.params.specs[index]
        return P.encode_param_value(self.codec, spec.name, self.params[spec.name], spec.param_type, len(self.params), index)

    def _on_param_request_list(self, m, addr: Address) -> None:
        if self._for_me(m):
            for index in range(len(self.params)):
                self.send_frame(self._param_frame(index), addr)

    def _on_param_request_read(self, m, addr: Address) -> None:
        if not self._for_me(m):
            return
        if m.param_index >= 0:
            index = m.param_index if self.params.spec_at(m.param_index) else None
        else:
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
            index = self.params.index_of(name)
        if index is not None:
            self.send_frame(self._param_frame(index), addr)

    def _on_param_set(self, m, addr: Address) -> None:
        if not self._for_me(m):
            return
        name, value, param_type = P.decode_param(m)
        index = self.params.index_of(name)
        if index is None:
            return
        self.params.write(name, value, param_type)  # a refused write is answered with the unchanged value
        self.send_frame(self._param_frame(index), addr)

    # ---- key provisioning ---------------------------------------------------------------------
    @property
    def holds_key(self) -> bool:
        return self.codec.mav.signing.secret_key is not None

    def _on_setup_signing(self, m, addr: Address) -> None:
        """SETUP_SIGNING: set, rotate or (all-zero key, timestamp 0) remove the key, per docs/contracts.md.

        Accepted only while disarmed, and only from the trusted setup link (no key held yet) or
        signed with the key held; anything else is ignored and counted as ``bad_signature``.
        """
        if not self._for_me(m):
            return
        key = bytes(m.secret_key).ljust(KEY_LEN, b"\0")
        removal = key == bytes(KEY_LEN)
        if self.armed or (self.holds_key and not is_signed(m)) or (removal and m.initial_timestamp != 0):
            self.codec.rejects[RejectReason.BAD_SIGNATURE] += 1
            log.warning("drone %d %s: SETUP_SIGNING ignored (armed, unsigned or invalid)", self.number, self.stage.name)
            return
        signing = self.codec.mav.signing
        if removal:
            signing.secret_key = None
            signing.sign_outgoing = False
            log.info("drone %d %s: signing key removed", self.number, self.stage.name)
            return
        # outgoing timestamps never go back: the newest of the ground's, our last one and our GNSS clock's
        enable_signing(self.codec.mav, key, timestamp=max(m.initial_timestamp, signing.timestamp, self._signing_clock()))
        log.info("drone %d %s: signing key provisioned", self.number, self.stage.name)

    # ---- time synchronisation ----------------------------------------------------------------
    def _on_timesync(self, m, addr: Address) -> None:
        """Answer a TIMESYNC request (tc1 = 0) as ArduPilot and PX4 do: ts1 echoed, tc1 = our clock
        (ns since boot), addressed to the requester; signed when we hold a key. The station's
        liveness challenge is such a request."""
        request = Timesync.decode(m)
        if not request.is_request or request.target_system not in (0, self.system_id):
            return
        clock_ns = int((self.now() - self._boot_s) * 1e9)
        self.send_frame(request.answer(clock_ns, m.get_srcSystem(), m.get_srcComponent()).encode(self.codec), addr)

    # ---- MAVFTP and RTCM ----------------------------------------------------------------------
    def _on_ftp(self, m, addr: Address) -> None:
        if m.target_system not in (0, self.system_id):
            return
        for reply in self.ftp.handle(bytes(m.payload)):
            self.send(mavlink2.MAVLink_file_transfer_protocol_message(0, m.get_srcSystem(), m.get_srcComponent(), list(reply)), addr)

    def _file_written(self, path: str, data: bytes) -> None:
        if path == SHOW_PATH:
            self.load_show(data)
        elif path == LANDING_FILE_PATH:
            self.load_landing(data)
        elif path == LANDING_BUNDLE_PATH:
            self.load_landing_bundle(data)

    def _on_rtcm(self, m, addr: Address) -> None:
        data = self.rtcm_reassembler.push_message(m)
        if data is None:
            return
        for frame in self.rtcm_parser.feed(data):  # only CRC-24Q-valid frames count as corrections
            self.autopilot.feed_rtcm(frame.raw)


def _whole(value: float) -> int | None:
    """A command parameter as an integer, None when it is NaN or infinite."""
    return round(value) if math.isfinite(value) else None
