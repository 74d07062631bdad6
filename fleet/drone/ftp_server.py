"""The drone side of MAVFTP: an in-memory file system and its sessions, one per drone.

Payloads are encoded and decoded by ``fleet.mavlink.ftp``. A request repeated byte for byte
(a client's retry, or a duplicated datagram) gets the same reply again without being
executed twice, so retries are safe.
"""

from __future__ import annotations

import posixpath
import struct
from collections.abc import Callable
from dataclasses import dataclass

from fleet.mavlink.ftp import (
    MAX_DATA_LEN,
    DirectoryEntry,
    FtpErrorCode,
    FtpOpcode,
    FtpPayload,
    FtpPayloadError,
    data_path,
    mavftp_crc32,
)

MAX_SESSIONS = 4
MAX_BURST_REPLIES = 64  # per BurstReadFile request; the client asks again from where it stopped
INITIAL_DIRECTORIES = ("/", "/show")


@dataclass
class _Session:
    path: str
    writable: bool


class FtpServer:
    """Answers MAVFTP request payloads; ``on_write_closed(path, data)`` runs when a write session ends."""

    def __init__(self, on_write_closed: Callable[[str, bytes], None] | None = None) -> None:
        self.files: dict[str, bytearray] = {}
        self.directories: set[str] = set(INITIAL_DIRECTORIES)
        self.malformed = 0
        self._sessions: dict[int, _Session] = {}
        self._on_write_closed = on_write_closed
        self._last_request: bytes | None = None
        self._last_replies: list[bytes] = []
        self._ops: dict[int, Callable[[FtpPayload], FtpPayload | list[FtpPayload]]] = {
            FtpOpcode.NONE: lambda req: req.ack(),
            FtpOpcode.TERMINATE_SESSION: self._terminate,
            FtpOpcode.RESET_SESSIONS: self._reset,
            FtpOpcode.LIST_DIRECTORY: self._list,
            FtpOpcode.OPEN_FILE_RO: lambda req: self._open(req, writable=False, create=False),
            FtpOpcode.OPEN_FILE_WO: lambda req: self._open(req, writable=True, create=False),
            FtpOpcode.CREATE_FILE: lambda req: self._open(req, writable=True, create=True),
            FtpOpcode.READ_FILE: self._read,
            FtpOpcode.BURST_READ_FILE: self._burst_read,
            FtpOpcode.WRITE_FILE: self._write,
            FtpOpcode.REMOVE_FILE: self._remove,
            FtpOpcode.CREATE_DIRECTORY: self._mkdir,
            FtpOpcode.REMOVE_DIRECTORY: self._rmdir,
            FtpOpcode.TRUNCATE_FILE: self._truncate,
            FtpOpcode.CALC_FILE_CRC32: self._crc32,
        }

    def handle(self, payload: bytes) -> list[bytes]:
        """The reply payloads (251 bytes each) to one request payload; [] for a malformed one."""
        if payload == self._last_request:
            return self._last_replies
        try:
            request = FtpPayload.decode(payload)
        except FtpPayloadError:
            self.malformed += 1
            return []
        if request.opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
            return []  # a reply, not a request (another server on the link)
        op = self._ops.get(request.opcode)
        if request.size > MAX_DATA_LEN:
            replies = request.nak(FtpErrorCode.INVALID_DATA_SIZE)
        elif op is None:
            replies = request.nak(FtpErrorCode.UNKNOWN_COMMAND)
        else:
            replies = op(request)
        encoded = [r.encode() for r in (replies if isinstance(replies, list) else [replies])]
        self._last_request, self._last_replies = payload, encoded
        return encoded

    # ---- sessions -----------------------------------------------------------------------------
    def _open(self, req: FtpPayload, writable: bool, create: bool) -> FtpPayload:
        path = _normalise(data_path(req.data))
        if len(self._sessions) >= MAX_SESSIONS:
            return req.nak(FtpErrorCode.NO_SESSIONS_AVAILABLE)
        if path in self.directories:
            return req.nak(FtpErrorCode.FAIL)
        if path not in self.files:
            if not writable:
                return req.nak(FtpErrorCode.FILE_NOT_FOUND)
            if posixpath.dirname(path) not in self.directories:
                return req.nak(FtpErrorCode.FILE_NOT_FOUND)
            self.files[path] = bytearray()
        if create:
            self.files[path] = bytearray()
        session = min(set(range(MAX_SESSIONS)) - set(self._sessions))
        self._sessions[session] = _Session(path, writable)
        return req.ack(struct.pack("<I", len(self.files[path])), session=session, offset=0)

    def _terminate(self, req: FtpPayload) -> FtpPayload:
        session = self._sessions.pop(req.session, None)
        if session is None:
            return req.nak(FtpErrorCode.INVALID_SESSION)
        if session.writable and self._on_write_closed is not None and session.path in self.files:
            self._on_write_closed(session.path, bytes(self.files[session.path]))
        return req.ack()

    def reset_sessions(self) -> None:
        """Close every session without running ``on_write_closed`` (ResetSessions, or a reboot)."""
        self._sessions.clear()
        self._last_request, self._last_replies = None, []

    def _reset(self, req: FtpPayload) -> FtpPayload:
        self.reset_sessions()
        return req.ack()

    def _session(self, req: FtpPayload, writable: bool) -> _Session | None:
        session = self._sessions.get(req.session)
        if session is None or (writable and not session.writable) or session.path not in self.files:
            return None
        return session

    # ---- file data ----------------------------------------------------------------------------
    def _readable(self, req: FtpPayload) -> bytearray | FtpPayload:
        """The data of the file a read request names, or the NAK that answers it (no session, or EOF)."""
        session = self._session(req, writable=False)
        if session is None:
            return req.nak(FtpErrorCode.INVALID_SESSION)
        data = self.files[session.path]
        if req.offset >= len(data):
            return req.nak(FtpErrorCode.EOF)
        return data

    def _read(self, req: FtpPayload) -> FtpPayload:
        data = self._readable(req)
        if isinstance(data, FtpPayload):
            return data
        return req.ack(bytes(data[req.offset : req.offset + (req.size or MAX_DATA_LEN)]))

    def _burst_read(self, req: FtpPayload) -> FtpPayload | list[FtpPayload]:
        data = self._readable(req)
        if isinstance(data, FtpPayload):
            return data
        chunk = req.size or MAX_DATA_LEN
        replies = []
        for i, offset in enumerate(range(req.offset, len(data), chunk)):
            if i == MAX_BURST_REPLIES:
                break
            last = offset + chunk >= len(data) or i == MAX_BURST_REPLIES - 1
            reply = req.ack(bytes(data[offset : offset + chunk]), offset=offset, burst_complete=int(last))
            reply.seq_number = (req.seq_number + 1 + i) & 0xFFFF
            replies.append(reply)
        return replies

    def _write(self, req: FtpPayload) -> FtpPayload:
        session = self._session(req, writable=True)
        if session is None:
            return req.nak(FtpErrorCode.INVALID_SESSION)
        data = self.files[session.path]
        end = req.offset + len(req.data)
        if len(data) < end:
            data.extend(bytes(end - len(data)))
        data[req.offset : end] = req.data
        return req.ack()

    def _truncate(self, req: FtpPayload) -> FtpPayload:
        path = _normalise(data_path(req.data))
        if path not in self.files:
            return req.nak(FtpErrorCode.FILE_NOT_FOUND)
        data = self.files[path]
        if req.offset > len(data):
            return req.nak(FtpErrorCode.FAIL)
        del data[req.offset :]
        return req.ack()

    def _crc32(self, req: FtpPayload) -> FtpPayload:
        path = _normalise(data_path(req.data))
        if path not in self.files:
            return req.nak(FtpErrorCode.FILE_NOT_FOUND)
        return req.ack(struct.pack("<I", mavftp_crc32(bytes(self.files[path]))))

    # ---- names --------------------------------------------------------------------------------
    def _remove(self, req: FtpPayload) -> FtpPayload:
        path = _normalise(data_path(req.data))
        if path not in self.files:
            return req.nak(FtpErrorCode.FILE_NOT_FOUND)
        if any(s.path == path for s in self._sessions.values()):
            return req.nak(FtpErrorCode.FILE_PROTECTED)
        del self.files[path]
        return req.ack()

    def _mkdir(self, req: FtpPayload) -> FtpPayload:
        path = _normalise(data_path(req.data))
        if path in self.directories or path in self.files:
            return req.nak(FtpErrorCode.FILE_EXISTS)
        if posixpath.dirname(path) not in self.directories:
            return req.nak(FtpErrorCode.FILE_NOT_FOUND)
        self.directories.add(path)
        return req.ack()

    def _rmdir(self, req: FtpPayload) -> FtpPayload:
        path = _normalise(data_path(req.data))
        if path not in self.directories or path == "/":
            return req.nak(FtpErrorCode.FILE_NOT_FOUND)
        if self._children(path):
            return req.nak(FtpErrorCode.FAIL)
        self.directories.discard(path)
        return req.ack()

    def _children(self, directory: str) -> list[DirectoryEntry]:
        entries = [DirectoryEntry("D", posixpath.basename(d)) for d in self.directories if d != directory and posixpath.dirname(d) == directory]
        entries += [DirectoryEntry("F", posixpath.basename(f), len(data)) for f, data in self.files.items() if posixpath.dirname(f) == directory]
        return sorted(entries, key=lambda e: e.name)

    def _list(self, req: FtpPayload) -> FtpPayload:
        path = _normalise(data_path(req.data))
        if path not in self.directories:
            return req.nak(FtpErrorCode.FILE_NOT_FOUND)
        entries = self._children(path)
        if req.offset >= len(entries):
            return req.nak(FtpErrorCode.EOF)
        data = b""
        for entry in entries[req.offset :]:
            encoded = entry.encode()
            if len(data) + len(encoded) > MAX_DATA_LEN:
                break
            data += encoded
        return req.ack(data)


def _normalise(path: str) -> str:
    """An absolute, normalised path ('show/a' and '/show//a' are both '/show/a')."""
    return posixpath.normpath("/" + path.lstrip("/")) if path else "/"
