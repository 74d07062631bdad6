"""The landing bundle: every stored landing of one drone's slot in one file, uploaded with the show, so
that a planned landing needs no upload when commanded (docs/showfile.md, "The landing bundle").

The drone checks the bundle as a whole when it is written (magic, version, CRC32, index) and decodes
only the one landing ACTIVATE_LANDING names (``fleet.showfile.decode``, its own CRC32), when named.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from fleet.showfile import integrity_crc, with_integrity_crc

MAGIC = b"DSLB"
VERSION = 1
HEADER = struct.Struct("<4sHHII")
"""magic, version, count (landings), crc32 (zlib, of every byte but these four, at the show file's CRC_OFFSET:
``fleet.showfile.integrity_crc``), show_id (the show's)."""
ENTRY = struct.Struct("<III")
"""One index entry: the landing's show id (its files' header), offset (from the file's start), length (bytes)."""
MAX_LANDINGS = 0xFFFF


class BundleError(Exception):
    """The bundle cannot be used (truncated, corrupt, another version, an inconsistent index)."""


def encode_bundle(show_id: int, landings: dict[int, bytes]) -> bytes:
    """The bundle of the show ``show_id``: each landing's show file of one slot, by the landing's show id."""
    if len(landings) > MAX_LANDINGS:
        raise ValueError(f"{len(landings)} landings: a bundle holds at most {MAX_LANDINGS}")
    offset = HEADER.size + ENTRY.size * len(landings)
    index = []
    for landing_id, data in landings.items():
        index.append(ENTRY.pack(landing_id & 0xFFFFFFFF, offset, len(data)))
        offset += len(data)
    return with_integrity_crc(HEADER.pack(MAGIC, VERSION, len(landings), 0, show_id & 0xFFFFFFFF) + b"".join(index)
                              + b"".join(landings.values()))


@dataclass(frozen=True)
class LandingBundle:
    """A checked bundle: the show it belongs to and where each landing's file lies in ``data``."""

    show_id: int
    data: bytes
    index: dict[int, tuple[int, int]]
    """Landing show id -> (offset, length) in ``data``."""

    @classmethod
    def decode(cls, data: bytes) -> LandingBundle:
        """Check ``data`` as a whole (not the landings' own files: each is checked when named); BundleError if bad."""
        data = bytes(data)
        if len(data) < HEADER.size:
            raise BundleError(f"truncated: {len(data)} bytes, a header alone needs {HEADER.size}")
        magic, version, count, stored_crc, show_id = HEADER.unpack_from(data)
        if magic != MAGIC:
            raise BundleError(f"not a landing bundle (magic {magic!r}, expected {MAGIC!r})")
        if version != VERSION:
            raise BundleError(f"version {version} is not supported (this build reads version {VERSION})")
        if integrity_crc(data) != stored_crc:
            raise BundleError(f"corrupt: CRC32 mismatch (stored 0x{stored_crc:08x})")
        expected_s = HEADER.size + ENTRY.size * count
        if len(data) < expected_s:
            raise BundleError(f"truncated: {len(data)} bytes, an index of {count} landings ends at {expected_s}")
        index = {}
        for k in range(count):
            landing_id, offset, length = ENTRY.unpack_from(data, HEADER.size + ENTRY.size * k)
            if offset != expected_s or landing_id in index:
                raise BundleError(f"index entry {k}: offset {offset} (expected {expected_s}) or a repeated show id {landing_id:#010x}")
            index[landing_id] = (offset, length)
            expected_s += length
        if expected_s != len(data):
            raise BundleError(f"{len(data)} bytes, but its {count} landings end at {expected_s}")
        return cls(show_id, data, index)

    def file(self, landing_id: int) -> bytes | None:
        """The show file of landing ``landing_id`` (not yet decoded), or None if the bundle has none."""
        where = self.index.get(landing_id)
        return None if where is None else self.data[where[0]:where[0] + where[1]]
