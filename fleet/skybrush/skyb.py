"""The Skybrush binary show file (``.skyb``): one drone's trajectory and light program.

Layout (little-endian): ``skyb``, version (1 or 2); version 2 adds a feature byte whose bit 0
says a CRC32 follows (the reflected 0xEDB88320 polynomial started at zero and not inverted,
over the whole file with these four bytes read as zero). Then blocks: type (uint8), body
length (uint16), body. The trajectory block starts with a scale byte (bits 0-6: millimetres
per stored unit; bit 7: yaw present) and the start x, y, z (int16 units) and yaw (int16,
decidegrees); then segments: a header byte of four 2-bit fields (x, y, z, yaw from the least
significant bits: 1, 2, 4 or 8 Bezier control points), the duration (uint16, ms), and each
axis's control points after the first (int16 units; yaw in decidegrees), the first being the
previous segment's last. See docs/skybrush.md.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from fleet.skybrush.bezier import FitSegment, Path
from planner.errors import InputError

MAGIC = b"skyb"
VERSION = 2
FEATURE_CRC32 = 0x01
CRC_OFFSET = 6
BLOCK_HEADER = struct.Struct("<BH")
"""block type, body length in bytes."""
TRAJECTORY_HEADER = struct.Struct("<B4h")
"""scale (bit 7: yaw present), start x, y, z (units), start yaw (decidegrees)."""
SEGMENT_HEADER = struct.Struct("<BH")
"""four 2-bit control-point counts (x, y, z, yaw from bit 0), duration in ms."""
MAX_SEGMENT_MS = 0xFFFF
MAX_BLOCK_BYTES = 0xFFFF
POINTS_CODE = {1: 0, 2: 1, 4: 2, 8: 3}


class BlockType(IntEnum):
    TRAJECTORY = 1
    LIGHT_PROGRAM = 2
    COMMENT = 3
    RTH_PLAN = 4
    YAW_CONTROL = 5
    EVENT_LIST = 6


class SkybError(InputError):
    """A ``.skyb`` file that cannot be read: the message names the file and what is wrong."""


def skyb_crc32(data: bytes) -> int:
    """The file's CRC32: zlib's table, started at 0 and not inverted at the end."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


@dataclass(frozen=True)
class DroneFile:
    """One drone's decoded file. ``path`` in metres, Skybrush's frame; ``lights`` the program bytecode."""

    version: int
    path: Path
    lights: bytes | None


# ---------------------------------------------------------------- writing


def encode(trajectory: bytes, lights: bytes) -> bytes:
    """A version-2 file with a CRC32, a trajectory block and a light-program block."""
    body = b"".join(_block(kind, data) for kind, data in ((BlockType.TRAJECTORY, trajectory), (BlockType.LIGHT_PROGRAM, lights)))
    data = MAGIC + bytes([VERSION, FEATURE_CRC32]) + bytes(4) + body
    return data[:CRC_OFFSET] + struct.pack("<I", skyb_crc32(data)) + data[CRC_OFFSET + 4 :]


def _block(kind: BlockType, data: bytes) -> bytes:
    if len(data) > MAX_BLOCK_BYTES:
        raise ValueError(f"{kind.name.lower()} block of {len(data)} bytes exceeds the format's {MAX_BLOCK_BYTES}")
    return BLOCK_HEADER.pack(kind, len(data)) + data


def scale_for(extent_m: float) -> int:
    """Millimetres per stored unit so that +-``extent_m`` fits int16 (1 up to 32.767 m)."""
    scale = max(1, int(np.ceil(extent_m * 1000.0 / 32767.0)))
    if scale > 0x7F:
        raise ValueError(f"a show reaching {extent_m:.0f} m from its origin exceeds the format's range (about 4.1 km)")
    return scale


def encode_trajectory(start_units: np.ndarray, segments: list[FitSegment], dt: float, scale: int) -> bytes:
    """The trajectory block: ``start_units`` (3,) and ``segments`` in units of ``scale`` mm, no yaw."""
    out = bytearray(TRAJECTORY_HEADER.pack(scale, *(int(v) for v in start_units), 0))
    for segment in segments:
        duration_ms = int(round(segment.samples * dt * 1000))
        if duration_ms > MAX_SEGMENT_MS:
            raise ValueError(f"segment of {duration_ms} ms exceeds the format's {MAX_SEGMENT_MS} ms")
        header, coords = 0, []
        for axis in range(3):
            column = segment.points[:, axis]
            count = 1 if (column == column[0]).all() else column.size
            header |= POINTS_CODE[count] << (2 * axis)
            coords.extend(int(v) for v in column[1:count])
        out += SEGMENT_HEADER.pack(header, duration_ms) + struct.pack(f"<{len(coords)}h", *coords)
    return bytes(out)


# ---------------------------------------------------------------- reading


def decode(data: bytes, name: str) -> DroneFile:
    """Read a ``.skyb`` file (version 1 or 2); :class:`SkybError` names ``name`` and the fault."""
    if len(data) < 5 or data[:4] != MAGIC:
        raise SkybError(f"{name}: not a Skybrush binary show file (no 'skyb' magic)")
    version = data[4]
    if version not in (1, 2):
        raise SkybError(f"{name}: unknown .skyb version {version} (known: 1, 2)")
    offset = 5
    if version == 2:
        if len(data) < 6:
            raise SkybError(f"{name}: truncated header (no feature byte)")
        features = data[5]
        offset = 6
        if features & FEATURE_CRC32:
            if len(data) < 10:
                raise SkybError(f"{name}: truncated header (no CRC32)")
            offset = 10
    blocks: dict[int, bytes] = {}
    index = 0
    while offset < len(data):
        index += 1
        if len(data) - offset < BLOCK_HEADER.size:
            raise SkybError(f"{name}: block {index} truncated (header needs {BLOCK_HEADER.size} bytes, {len(data) - offset} left)")
        kind, length = BLOCK_HEADER.unpack_from(data, offset)
        offset += BLOCK_HEADER.size
        if len(data) - offset < length:
            label = BlockType(kind).name.lower() if kind in BlockType._value2member_map_ else f"type {kind}"
            raise SkybError(f"{name}: block {index} ({label}) truncated: {length} bytes declared, {len(data) - offset} present")
        blocks.setdefault(kind, data[offset : offset + length])
        offset += length
    if version == 2 and data[5] & FEATURE_CRC32:  # after the blocks, so that a cut file says "truncated"
        stored = struct.unpack_from("<I", data, CRC_OFFSET)[0]
        actual = skyb_crc32(data[:CRC_OFFSET] + bytes(4) + data[CRC_OFFSET + 4 :])
        if stored != actual:
            raise SkybError(f"{name}: CRC32 mismatch (header {stored:#010x}, contents {actual:#010x}): corrupt file")
    if BlockType.TRAJECTORY not in blocks:
        raise SkybError(f"{name}: no trajectory block")
    return DroneFile(version, decode_trajectory(blocks[BlockType.TRAJECTORY], name), blocks.get(BlockType.LIGHT_PROGRAM))


def decode_trajectory(body: bytes, name: str) -> Path:
    """The trajectory block as a :class:`Path` in metres (Skybrush's frame); yaw is read and dropped."""
    if len(body) < TRAJECTORY_HEADER.size:
        if body and body[0] & 0x7F == 0:
            return Path(np.zeros(3), np.zeros(0), np.zeros((0, 8, 3)))
        raise SkybError(f"{name}: trajectory block truncated ({len(body)} bytes, the header needs {TRAJECTORY_HEADER.size})")
    flags, x, y, z, _yaw = TRAJECTORY_HEADER.unpack_from(body, 0)
    unit_m = (flags & 0x7F) / 1000.0
    start = np.array([x, y, z], dtype=np.float64) * unit_m
    if unit_m == 0:  # scale zero: an empty trajectory, resting at the start
        return Path(start, np.zeros(0), np.zeros((0, 8, 3)))
    offset, previous, segments = TRAJECTORY_HEADER.size, start, []
    number = 0
    while offset < len(body):
        number += 1
        if len(body) - offset < SEGMENT_HEADER.size:
            raise SkybError(f"{name}: trajectory segment {number} truncated (header)")
        header, duration_ms = SEGMENT_HEADER.unpack_from(body, offset)
        offset += SEGMENT_HEADER.size
        counts = [1 << ((header >> (2 * axis)) & 0x03) for axis in range(4)]
        needed = 2 * sum(c - 1 for c in counts)
        if len(body) - offset < needed:
            raise SkybError(f"{name}: trajectory segment {number} truncated ({needed} bytes of control points, {len(body) - offset} left)")
        axes = []
        for axis in range(3):
            values = struct.unpack_from(f"<{counts[axis] - 1}h", body, offset)
            offset += 2 * (counts[axis] - 1)
            axes.append(np.concatenate([[previous[axis]], np.asarray(values, dtype=np.float64) * unit_m]))
        offset += 2 * (counts[3] - 1)  # yaw: droneshow flies with a fixed heading
        segments.append((duration_ms / 1000.0, axes))
        previous = np.array([a[-1] for a in axes])
    return Path.from_bezier(start, segments)
