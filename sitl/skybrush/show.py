"""The show a simulated Skybrush-firmware drone has loaded from ``/collmot/show.skyb``.

Read with droneshow's own ``.skyb`` reader (``fleet.skybrush.skyb``): trajectory in Skybrush's frame
(+X along the orientation, +Y to its left, +Z up, metres from the show origin, time 0 = start time)
and the light program.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleet.skybrush import lights, skyb
from fleet.skybrush.bezier import Path
from fleet.skybrush.convert import from_skybrush

TAKEOFF_CLIMB_M = 0.1
"""The trajectory's takeoff is the first moment it is this far above its start."""
SCAN_DT_S = 0.04
"""Step at which the trajectory is scanned for its takeoff time when loaded."""
DERIVATIVE_DT_S = 0.02
"""Half-step of the central differences that give the trajectory's velocity and acceleration."""


@dataclass(frozen=True)
class LoadedShow:
    """``path`` (Skybrush frame, m); ``takeoff_s`` when it first climbs (None: never, so no valid
    takeoff time); ``program`` the light program (None: dark)."""

    path: Path
    takeoff_s: float | None
    program: lights.Program | None

    @classmethod
    def from_file(cls, data: bytes, name: str) -> LoadedShow:
        """Decode ``data``; :class:`~fleet.skybrush.skyb.SkybError` when it is not a valid show file."""
        drone_file = skyb.decode(data, name)
        path = drone_file.path
        t = np.arange(0.0, path.total_s + SCAN_DT_S, SCAN_DT_S)
        climbed = np.flatnonzero(path.position_at(t)[:, 2] > path.start[2] + TAKEOFF_CLIMB_M)
        takeoff_s = float(t[climbed[0]]) if climbed.size else None
        program = None
        if drone_file.lights is not None:
            program = lights.Program(drone_file.lights, int(np.ceil(path.total_s * 1000)) + lights.UNIT_MS)
        return cls(path, takeoff_s, program)

    @property
    def duration_s(self) -> float:
        return self.path.total_s

    def show_frame_motion(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s) and acceleration (m/s^2) at show time ``t_s``, each (3,) in
        droneshow's show frame (the orientation as its heading)."""
        h = DERIVATIVE_DT_S
        before, now, after = from_skybrush(self.path.position_at(np.array([t_s - h, t_s, t_s + h])))
        return now, (after - before) / (2 * h), (after - 2 * now + before) / (h * h)

    def color(self, t_s: float) -> tuple[int, int, int]:
        """The light program's colour at show time ``t_s`` (black without a program)."""
        if self.program is None:
            return 0, 0, 0
        r, g, b = (int(c) for c in self.program.color_at(np.array([max(t_s, 0.0)]))[0])
        return r, g, b
