"""Curved legs through via points: leave a flat layer along its normal, come into one along its normal.

A straight leg that comes into a dense flat formation at a slant passes within the separation of
the targets next to its own, so a row of the formation fills one drone after the other. A curved
leg avoids that: drone i flies S_i -> S_i + h n_s -> T_i - h n_e -> T_i (n_s, n_e: the normals of
the start and end formations where they are locally flat, each signed towards the other end of the
leg; no via point where a formation is not flat), and in its last h metres every drone moves
parallel to its neighbours.

Each piece of the polyline is flown on its own jerk-limited rest-to-rest S-curve, and the pieces
are superposed: a piece starts ``blend`` x (the previous piece's braking time) before the previous
one stops, so the drone rounds the corner without stopping. When the braking of one piece and the
speeding up of the next are mirror images, speed stays under the cruise speed and acceleration and
jerk grow by at most 2 sin(corner / 2); each drone takes the largest blend of BLENDS whose sampled
speed, acceleration and jerk (the verifier's finite differences) are within the limits, and blend 0
(a stop at each via point) always is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planner.limits import Limits
from planner.profiles import rest_to_rest_time, sample_rest_to_rest
from planner.similarity_motion import limit_excess_per_drone

BLENDS = (1.0, 0.75, 0.5, 0.25, 0.0)  # tried per drone in this order; 0: stop at each via point
ROUNDING = 1e-6  # relative slack on the planning limits (themselves limit_margin below the true ones)
NORMAL_NEIGHBOURS = 8  # points of the formation that fit the local plane at each point
FLAT_RATIO = 0.05  # a point is on a flat layer when its neighbours' smallest variance is under this x the middle one
MIN_CORNER_DEG = 8.0  # a via point whose corner would be smaller is left out (the leg is already along the normal)
MAX_CORNER_DEG = 55.0  # ... or larger (a blended corner over 60 degrees needs more than the braking acceleration)
OUTWARD_SLACK = 0.2  # a via point may point this much (cosine) towards the formation's centre (a flat layer: 0)


@dataclass
class Tracks:
    """Sampled tracks, one per drone, from departure: positions (n, steps, 3) metres, at rest after ``arrival`` (n,) steps."""

    positions: np.ndarray
    arrival: np.ndarray
    dt: float


def flat_normals(points: np.ndarray) -> np.ndarray:
    """(n, 3) unit normal of the formation at each point where it is locally flat, zeros elsewhere."""
    n = len(points)
    if n <= NORMAL_NEIGHBOURS:
        return np.zeros((n, 3))
    _, near = cKDTree(points).query(points, k=NORMAL_NEIGHBOURS + 1)
    local = points[near] - points[near].mean(axis=1, keepdims=True)
    values, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    flat = values[:, 0] < FLAT_RATIO * values[:, 1]
    return np.where(flat[:, None], vectors[:, :, 0], 0.0)


def via_points(start: np.ndarray, end: np.ndarray, via_m: float) -> list[np.ndarray]:
    """The polyline of every drone, start (n, 3) -> end (n, 3): [start, lifted start, lowered end, end], each (n, 3).

    A via point is the leg's end point moved min(via_m, 0.3 x the leg) along the formation's normal
    there, on the side of the other end of the leg; where the formation is not flat, where the
    corner would be under MIN_CORNER_DEG or over MAX_CORNER_DEG, or where the via point would lie
    towards the formation's centre, the via point is the end point itself (a piece of length 0).
    """
    leg = end - start
    length = np.linalg.norm(leg, axis=1, keepdims=True)
    direction = np.divide(leg, length, out=np.zeros_like(leg), where=length > 0)
    lift = np.minimum(via_m, 0.3 * length[:, 0])  # a short leg gets a low via point
    lifted, lowered = start.copy(), end.copy()
    for point, sign, out in ((start, 1.0, lifted), (end, -1.0, lowered)):
        normals = flat_normals(point)
        along = np.einsum("ij,ij->i", normals, direction)
        # the via point's offset: along the normal, on the side the leg comes from (end) or goes to (start)
        offset = normals * (np.sign(along) * sign)[:, None]
        use = (np.abs(along) < np.cos(np.radians(MIN_CORNER_DEG))) & (np.abs(along) > np.cos(np.radians(MAX_CORNER_DEG)))
        # never into the formation (the far side of a closed surface): the via point must not be nearer its centre
        outward = point - point.mean(axis=0)
        use &= np.einsum("ij,ij->i", offset, outward) >= -OUTWARD_SLACK * np.linalg.norm(outward, axis=1)
        out[use] = point[use] + offset[use] * lift[use, None]
    return [start, lifted, lowered, end]


def _piece_tracks(points: list[np.ndarray], blend: float, limits: Limits, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(positions (n, steps, 3), arrival (n,) steps) of the superposed pieces with one blend for every drone."""
    pieces = [b - a for a, b in zip(points[:-1], points[1:])]
    lengths = [np.linalg.norm(p, axis=1) for p in pieces]
    durations = [np.atleast_1d(rest_to_rest_time(length, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3))
                 for length in lengths]
    # braking time of a piece: half of it, or the speeding up part of a piece that cruises
    cruise_half = float(rest_to_rest_time(1e9, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)) - 1e9 / limits.vmax_mps
    halves = [np.minimum(d / 2.0, cruise_half) for d in durations]
    begin = [np.zeros(len(points[0]))]
    for k in range(1, len(pieces)):
        moving = lengths[k] > 0
        overlap = np.where(moving, blend * np.minimum(halves[k - 1], halves[k]), 0.0)
        begin.append(begin[k - 1] + durations[k - 1] - overlap)
    finish = np.max([b + d for b, d in zip(begin, durations)], axis=0)
    arrival = np.ceil(finish / dt - 1e-9).astype(np.int64)
    t = np.arange(int(arrival.max(initial=0)) + 1) * dt
    positions = np.repeat(points[0][:, None, :], len(t), axis=1)
    for piece, length, start_s in zip(pieces, lengths, begin):
        along, _, _ = sample_rest_to_rest(length, t[None, :] - start_s[:, None], limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)
        unit = np.divide(piece, length[:, None], out=np.zeros_like(piece), where=length[:, None] > 0)
        positions += unit[:, None, :] * along[..., None]
    steps = np.arange(len(t))
    positions[steps[None, :] >= arrival[:, None]] = points[-1][np.nonzero(steps[None, :] >= arrival[:, None])[0]]
    return positions, arrival


def curved_tracks(start: np.ndarray, end: np.ndarray, via_m: float, limits: Limits, dt: float) -> Tracks:
    """Every drone's curved leg start (n, 3) -> end (n, 3) through its via points, within ``limits`` at the samples."""
    points = via_points(start, end, via_m)
    n = len(start)
    rows: list[np.ndarray | None] = [None] * n
    arrival = np.zeros(n, dtype=np.int64)
    for blend in BLENDS:
        positions, arrived = _piece_tracks(points, blend, limits, dt)
        within = (limit_excess_per_drone(positions, dt, limits) <= 1.0 + ROUNDING) | (blend == 0.0)
        for d in np.flatnonzero(within & np.array([row is None for row in rows])):
            rows[d] = positions[d, : arrived[d] + 1].copy()
            arrival[d] = arrived[d]
    steps = int(arrival.max(initial=0)) + 1
    out = np.empty((n, steps, 3))
    for d, row in enumerate(rows):
        out[d, : len(row)] = row
        out[d, len(row):] = row[-1]
    return Tracks(out, arrival, dt)
