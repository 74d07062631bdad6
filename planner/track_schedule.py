"""Departure delays for drones on fixed sampled tracks (curved legs), chosen greedily as for straight legs.

The tracks (planner.curved_legs.Tracks) are fixed; only the step at which each drone leaves is
free. As in planner.departure_schedule: pairs whose tracks pass within the separation are found
with a cKDTree over points about TRACK_SAMPLE_SPACING_M apart along each track, each pair is
checked only in the steps in which both drones are on the parts of their tracks near the other,
and there only at the steps where one of them does not move affinely (rest and straight cruise
are affine) and at the window's ends, the closest approach being taken between consecutive kept
samples: exactly what the sampled plan flies. Drones go in the order of the ordering rules
(longest track first; a drone whose track passes over another's target first; a drone sitting on
another's track leaves before it comes by), each at the first departure that keeps it clear of
every drone before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planner.curved_legs import Tracks
from planner.departure_schedule import (
    BEND_TOLERANCE_M,
    FOREVER,
    ScheduleError,
    _clamp,
    _clashing_owners,
    _window_samples,
    order_by_rules,
)

TRACK_SAMPLE_SPACING_M = 2.0  # spacing of the track points that find conflict candidates
BEND_INTERVALS = 4  # intervals per track covering every step at which it does not move affinely
SKIP_BATCH = 16  # departures tried at once against the drone that blocked the last try


@dataclass
class TrackPairs:
    """Pairs (i < j) whose tracks pass within the separation; window_i, window_j (P, 2): steps after
    departure [first, last] during which i (resp. j) is near the other's track, +-FOREVER for open ends."""

    i: np.ndarray
    j: np.ndarray
    window_i: np.ndarray
    window_j: np.ndarray


def _track_points(tracks: Tracks) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(owner, step, previous step, next step) of points about TRACK_SAMPLE_SPACING_M apart along each track (ends included)."""
    positions, arrival = tracks.positions, tracks.arrival
    travelled = np.concatenate([np.zeros((len(positions), 1)),
                                np.cumsum(np.linalg.norm(np.diff(positions, axis=1), axis=2), axis=1)], axis=1)
    key = np.floor(travelled / TRACK_SAMPLE_SPACING_M)
    steps = np.arange(positions.shape[1])
    keep = np.zeros(key.shape, dtype=bool)
    keep[:, 0] = True
    keep[:, 1:] = key[:, 1:] != key[:, :-1]
    keep[np.arange(len(positions)), arrival] = True
    keep &= steps[None, :] <= arrival[:, None]
    owner, step = np.nonzero(keep)
    first = np.r_[True, owner[1:] != owner[:-1]]
    last = np.r_[owner[1:] != owner[:-1], True]
    previous = np.where(first, step, np.r_[step[:1], step[:-1]])
    following = np.where(last, step, np.r_[step[1:], step[-1:]])
    return owner, step, previous, following


def track_pairs(tracks: Tracks, radius_m: float) -> TrackPairs:
    """Every pair of tracks that may pass within radius_m (a superset), with the steps each is near the other."""
    owner, step, previous, following = _track_points(tracks)
    points = tracks.positions[owner, step]
    max_step_m = float(np.linalg.norm(np.diff(tracks.positions, axis=1), axis=2).max(initial=0.0))
    # two tracks within radius have kept points within radius + spacing + a step of each other
    hits = cKDTree(points).query_pairs(radius_m + TRACK_SAMPLE_SPACING_M + 2 * max_step_m, output_type="ndarray")
    hits = hits[owner[hits[:, 0]] != owner[hits[:, 1]]]
    n = len(tracks.positions)
    a = np.concatenate([hits[:, 0], hits[:, 1]])  # each hit seen from both of its tracks
    b = np.concatenate([hits[:, 1], hits[:, 0]])
    code = np.minimum(owner[a], owner[b]) * n + np.maximum(owner[a], owner[b])
    side = owner[a] > owner[b]  # False: a is the pair's i
    record = code * 2 + side
    order = np.argsort(record, kind="stable")
    record, a = record[order], a[order]
    heads = np.flatnonzero(np.r_[True, record[1:] != record[:-1]])
    low = np.minimum.reduceat(previous[a], heads) if len(heads) else np.zeros(0, dtype=np.int64)
    high = np.maximum.reduceat(following[a], heads) if len(heads) else np.zeros(0, dtype=np.int64)
    codes, sides, drones = record[heads] // 2, record[heads] % 2, owner[a[heads]]
    low = np.where(low <= 0, -FOREVER, low)
    high = np.where(high >= tracks.arrival[drones], FOREVER, high)
    pairs = np.unique(codes)
    window = np.zeros((2, len(pairs), 2), dtype=np.int64)
    where = np.searchsorted(pairs, codes)
    window[sides, where, 0], window[sides, where, 1] = low, high
    return TrackPairs(pairs // n, pairs % n, window[0], window[1])


def track_bends(tracks: Tracks) -> np.ndarray:
    """(n, BEND_INTERVALS, 2) steps after departure [first, last] covering every step at which a track is not affine."""
    positions = tracks.positions
    padded = np.concatenate([positions[:, :1], positions, positions[:, -1:]], axis=1)
    bent = np.linalg.norm(padded[:, 2:] - 2.0 * padded[:, 1:-1] + padded[:, :-2], axis=2) > BEND_TOLERANCE_M
    out = np.zeros((len(positions), BEND_INTERVALS, 2), dtype=np.int64)
    for d in range(len(positions)):
        steps = np.flatnonzero(bent[d])
        if not len(steps):
            continue
        gaps = np.diff(steps)
        cuts = np.sort(np.argsort(-gaps, kind="stable")[: BEND_INTERVALS - 1])
        cuts = cuts[gaps[cuts] > 1]
        firsts = np.r_[steps[0], steps[cuts + 1]]
        lasts = np.r_[steps[cuts], steps[-1]]
        out[d, : len(firsts), 0], out[d, : len(firsts), 1] = firsts, lasts
        out[d, len(firsts):] = out[d, len(firsts) - 1]
    return out


def track_order(tracks: Tracks, start: np.ndarray, end: np.ndarray, radius_m: float) -> np.ndarray:
    """The scheduling order: longest track first, subject to the ordering rules (planner.departure_schedule)."""
    owner, step, previous, following = _track_points(tracks)
    tree = cKDTree(tracks.positions[owner, step])
    first, second = [], []
    for spots, over_first in ((end, True), (start, False)):
        track, spot = _near_spots(tracks, tree, owner, previous, following, spots, radius_m)
        # over a target: the track's drone goes first; on a track: the sitting drone leaves first
        first.append(track if over_first else spot)
        second.append(spot if over_first else track)
    return order_by_rules(np.concatenate(first), np.concatenate(second), tracks.arrival.astype(np.float64))


def _near_spots(tracks: Tracks, tree: cKDTree, owner, previous, following, spots: np.ndarray,
                radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(track, spot): the tracks that pass within radius_m of another drone's spot (spots[k] is drone k's), exactly at the samples."""
    near = tree.query_ball_point(spots, radius_m + TRACK_SAMPLE_SPACING_M)
    spot = np.repeat(np.arange(len(spots)), [len(k) for k in near])
    point = np.concatenate([np.asarray(k, dtype=np.int64) for k in near]) if len(spot) else spot
    other = owner[point] != spot
    spot, point = spot[other], point[other]
    # the samples between a kept point's neighbours hold the closest ones near it
    width = int((following - previous).max(initial=0)) + 1
    steps = np.minimum(previous[point][:, None] + np.arange(width), following[point][:, None])
    distance = np.linalg.norm(tracks.positions[owner[point][:, None], steps] - spots[spot][:, None], axis=2).min(axis=1, initial=np.inf)
    close = distance < radius_m
    code = np.unique(owner[point[close]] * len(spots) + spot[close])
    return code // len(spots), code % len(spots)


def schedule_tracks(tracks: Tracks, pairs: TrackPairs, order: np.ndarray, separation_m: float, delay_step: int,
                    max_delay: int, vmax_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """(delay (n,) steps, blocker (n,): the drone that made each wait, -1 none) keeping every pair separation_m apart.

    Raises planner.departure_schedule.ScheduleError naming the first drone that finds no departure
    up to max_delay steps.
    """
    n, length = tracks.positions.shape[:2]
    flat = tracks.positions.reshape(-1, 3)
    bends = track_bends(tracks)
    reach = float(np.hypot(separation_m, 1.01 * vmax_mps * tracks.dt))
    delay = np.zeros(n, dtype=np.int64)
    blocker = np.full(n, -1, dtype=np.int64)
    scheduled = np.zeros(n, dtype=bool)
    drone = np.concatenate([pairs.i, pairs.j])
    other = np.concatenate([pairs.j, pairs.i])
    own = np.concatenate([pairs.window_i, pairs.window_j])
    theirs = np.concatenate([pairs.window_j, pairs.window_i])
    by_drone = np.argsort(drone, kind="stable")
    bounds = np.searchsorted(drone[by_drone], np.arange(n + 1))

    def clashing(d: int, departures: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(k,) bool: drone d leaving at departures[k] comes within separation_m of other[rows[k]] (scheduled)."""
        o = other[rows]
        shift = delay[o]
        lo = np.maximum(np.maximum(own[rows, 0] + departures, theirs[rows, 0] + shift), 0)
        hi = np.minimum(np.minimum(own[rows, 1] + departures, theirs[rows, 1] + shift),
                        np.maximum(tracks.arrival[d] + departures, tracks.arrival[o] + shift) + 1)
        out = np.zeros(len(rows), dtype=bool)
        live = np.flatnonzero(lo <= hi)
        if not len(live):
            return out
        pair_bends = np.concatenate([bends[d][None] + departures[live, None, None],
                                     bends[o[live]] + shift[live, None, None]], axis=1)
        owner, steps = _window_samples(lo[live], hi[live] + 1, pair_bends)
        mine = flat[d * length + _clamp(steps - departures[live][owner], length - 1)]
        them = flat[o[live][owner] * length + _clamp(steps - shift[live][owner], length - 1)]
        out[live[_clashing_owners(mine - them, owner, steps, separation_m, reach)]] = True
        return out

    for d in order:
        rows = by_drone[bounds[d] : bounds[d + 1]]
        rows = rows[scheduled[other[rows]]]
        m, last = 0, -1
        while True:
            if m > max_delay:
                raise ScheduleError(int(d), int(last), m * tracks.dt)
            if last >= 0:  # the drone that blocked the last try: many departures against it at once
                row = rows[other[rows] == last][0]
                departures = np.arange(m, min(m + SKIP_BATCH * delay_step, max_delay + 1), delay_step)
                clear = np.flatnonzero(~clashing(d, departures, np.full(len(departures), row)))
                if not len(clear):
                    m = int(departures[-1]) + delay_step
                    continue
                m = int(departures[clear[0]])
            hit = np.flatnonzero(clashing(d, np.full(len(rows), m), rows))
            if not len(hit):
                break
            last = int(other[rows[hit[0]]])
            m += delay_step
        delay[d], blocker[d], scheduled[d] = m, last, True
    return delay, blocker


def track_positions(tracks: Tracks, delay: np.ndarray) -> np.ndarray:
    """(steps, n, 3) the plan: every drone on its track from its departure, closed by one sample at rest."""
    length = tracks.positions.shape[1]
    steps = int((delay + tracks.arrival).max(initial=0)) + 2
    local = _clamp(np.arange(steps)[:, None] - delay[None, :], length - 1)
    return tracks.positions[np.arange(len(delay))[None, :], local]
