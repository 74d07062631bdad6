"""Turn the bytes stored at ``/show/show.bin`` into a ``ShowProgram``, refusing bad files."""

from __future__ import annotations

from dataclasses import dataclass

from collections.abc import Callable

from fleet import geo, showfile
from fleet.drone.show_program import FrameTransform, ShowProgram
from fleet.mavlink import params as P
from fleet.mavlink.ftp import mavftp_crc32

SHOW_PATH = "/show/show.bin"


class ShowLoadError(Exception):
    """The stored show file cannot be flown (corrupt, truncated, wrong version)."""


@dataclass(frozen=True)
class LoadedShow:
    """What the drone reports about a loaded file: its MAVFTP CRC32 and the header's show id and frame."""

    crc32: int
    show_id: int
    origin: tuple[float, float, float]
    heading_deg: float

    def frame_params(self) -> dict[str, int | float]:
        """The header's show frame as the parameters SHOW_ORIG_LAT/LON (degE7), SHOW_ORIG_ALT (m), SHOW_HEADING (deg)."""
        lat, lon, alt = self.origin
        return {P.SHOW_ORIG_LAT: geo.deg_to_e7(lat), P.SHOW_ORIG_LON: geo.deg_to_e7(lon), P.SHOW_ORIG_ALT: alt,
                P.SHOW_HEADING: self.heading_deg}  # fmt: skip


def load_show_program(
    data: bytes, show_transform: Callable[[tuple[float, float, float], float], FrameTransform]
) -> tuple[ShowProgram, LoadedShow]:
    """Decode ``data`` (CRC checked by ``fleet.showfile``) and place it in the autopilot's local frame
    through ``show_transform(origin, heading_deg)``."""
    try:
        trajectory = showfile.decode(data)
    except showfile.ShowFileError as exc:
        raise ShowLoadError(str(exc)) from None
    header = trajectory.header
    origin = (float(header.origin_lat_deg), float(header.origin_lon_deg), float(header.origin_alt_m))
    heading = float(header.heading_deg)
    program = ShowProgram(trajectory, show_transform(origin, heading))
    return program, LoadedShow(mavftp_crc32(data), int(header.show_id) & 0xFFFFFFFF, origin, heading)
