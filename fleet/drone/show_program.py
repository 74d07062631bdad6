"""A decoded show file made ready to fly: setpoints in the autopilot's local frame and stage times."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleet import geo
from fleet.stage import ShowStage

AIRBORNE_HEIGHT_M = 2.0  # above its ground point a drone counts as taken off / not yet landing
GEOFENCE_MARGIN_M = 5.0  # beyond the trajectory's bounding box
STAGE_SAMPLE_S = 0.1


@dataclass(frozen=True)
class FrameTransform:
    """local = rotation @ show + offset (metres); a rigid approximation valid over a show's extent."""

    rotation: np.ndarray  # (3, 3)
    offset: np.ndarray  # (3,)

    def apply(self, points: np.ndarray) -> np.ndarray:
        return points @ self.rotation.T + self.offset


def show_to_local(local_origin: tuple[float, float, float], origin: tuple[float, float, float], heading_deg: float) -> FrameTransform:
    """The rigid map from a show frame (WGS84 ``origin``, ``heading_deg``) into the ENU frame around ``local_origin``."""
    probe = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    local = geo.geodetic_to_show(geo.show_to_geodetic(probe, origin, heading_deg), local_origin, 0.0)
    offset = local[0]
    axes = local[1:] - offset  # rows: images of the show x, y, z unit vectors
    return FrameTransform(rotation=axes.T, offset=offset)


class ShowProgram:
    """One drone's trajectory in the autopilot's local frame, with its stage timeline and geofence.

    ``trajectory`` is a ``fleet.showfile.ShowTrajectory`` (show-frame metres, seconds since start).
    """

    def __init__(self, trajectory, to_world: FrameTransform) -> None:
        self.trajectory = trajectory
        self.to_world = to_world
        self.duration_s = float(trajectory.duration_s)
        times = np.arange(0.0, self.duration_s + STAGE_SAMPLE_S, STAGE_SAMPLE_S)
        times[-1] = min(times[-1], self.duration_s)
        path = to_world.apply(np.asarray(trajectory.position_at(times), dtype=np.float64))
        self.first_point = path[0]
        self.last_point = path[-1]
        high = np.nonzero(path[:, 2] - path[0, 2] >= AIRBORNE_HEIGHT_M)[0]
        self.takeoff_done_s = float(times[high[0]]) if high.size else self.duration_s
        self.landing_start_s = float(times[high[-1]]) if high.size else self.duration_s
        self.fence_min = path.min(axis=0) - GEOFENCE_MARGIN_M
        self.fence_max = path.max(axis=0) + GEOFENCE_MARGIN_M

    def setpoint(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration) (3,) in the local frame at show time ``t_s``."""
        t = min(max(t_s, 0.0), self.duration_s)
        rot = self.to_world.rotation
        position, velocity, acceleration = self.trajectory.setpoint_at(t)  # one evaluation, not three
        position = self.to_world.apply(position)
        if t_s >= self.duration_s:
            return position, np.zeros(3), np.zeros(3)
        return position, rot @ velocity, rot @ acceleration

    def stage_at(self, t_s: float) -> ShowStage:
        if t_s < self.takeoff_done_s:
            return ShowStage.TAKEOFF
        if t_s < self.landing_start_s:
            return ShowStage.SHOW
        return ShowStage.LANDING

    def inside_fence(self, position: np.ndarray) -> bool:
        return bool(np.all(position >= self.fence_min) and np.all(position <= self.fence_max))
