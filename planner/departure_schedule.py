"""Per-drone departure delays for straight legs, chosen greedily so that no two drones come too close.

Every drone flies its straight leg on its own time-optimal profile; only the moment it leaves
is free. Two drones can only meet where their legs pass within the separation of each other,
so the scheduler works on those *conflict candidates* alone (found with a cKDTree over points
sampled along the legs), and for each pair only in the time window where both drones are on
the part of their leg that is near the other leg.

Drones are scheduled one by one in a precedence order (``ordering_rules``), each taking the
smallest delay that keeps it clear of every drone scheduled before it, checked at the sample
times and between them (closest approach of the straight segments between samples).

The clash checks are the hot path. A pair is checked only at the steps where one of the two
drones speeds up or slows down, and at the ends of its window: in between both rest or cruise,
so their relative motion is affine and one segment stands for the whole stretch, exactly (the
work does not grow with the length of a cruise). A sample inside the separation settles a pair,
and one-step segments are measured exactly only if an end is within sqrt(separation^2 + step^2).
Positions are computed from the profiles (metres along each leg per step) at the steps checked.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from planner.limits import Limits
from planner.profiles import rest_to_rest_time, sample_rest_to_rest

LEG_SAMPLE_SPACING_M = 2.0  # spacing of the points that find conflict candidates
NEAR_INTERVAL_SAMPLES = 48  # points per leg that bound the part of it near another leg


@dataclass
class Legs:
    """Straight legs start -> end (n,3) metres, each flown on the time-optimal profile of ``limits``.

    A leg may be flown slower, stretched in time to ``duration_s`` (speed, acceleration and jerk
    then drop by the stretch factor to its first, second and third power).
    """

    start: np.ndarray
    end: np.ndarray
    limits: Limits
    dt: float

    def __post_init__(self):
        delta = self.end - self.start
        self.length_m = np.linalg.norm(delta, axis=1)
        self.direction = np.divide(delta, self.length_m[:, None], out=np.zeros_like(delta), where=self.length_m[:, None] > 0)
        lim = self.limits
        self.fastest_s = np.atleast_1d(rest_to_rest_time(self.length_m, lim.vmax_mps, lim.amax_mps2, lim.jmax_mps3))

    def to(self, end: np.ndarray) -> Legs:
        """Legs from the same starts to ``end`` (n, 3), sharing the sampled profiles already made.

        A profile depends only on the leg's length and duration (same limits and dt), so a
        reschedule after a target exchange samples only the legs it changed.
        """
        legs = Legs(self.start, end, self.limits, self.dt)
        legs.__dict__["_rows_cache"] = self.__dict__.setdefault("_rows_cache", {})
        return legs

    def profile(self, drones: np.ndarray, duration_s: np.ndarray, steps: int) -> np.ndarray:
        """(len(drones), steps) metres along each leg at steps 0.. after departure, stretched to duration_s."""
        lim = self.limits
        stretch = self.fastest_s[drones] / np.maximum(duration_s, self.fastest_s[drones])
        t = np.arange(steps)[None, :] * self.dt * stretch[:, None]
        along, _, _ = sample_rest_to_rest(self.length_m[drones], t, lim.vmax_mps, lim.amax_mps2, lim.jmax_mps3)
        arrived = np.arange(steps)[None, :] * self.dt >= np.maximum(duration_s, self.fastest_s[drones])[:, None] - 1e-9
        return np.where(arrived, self.length_m[drones][:, None], along)


@dataclass
class ConflictPairs:
    """Pairs of drones (i < j) whose legs pass within the separation, with the part of each leg near the other.

    near_i, near_j: (P, 2) metres along drone i's (resp. j's) leg, see ``_near_interval``.
    """

    i: np.ndarray
    j: np.ndarray
    near_i: np.ndarray
    near_j: np.ndarray

    def subset(self, keep: np.ndarray) -> "ConflictPairs":
        return ConflictPairs(self.i[keep], self.j[keep], self.near_i[keep], self.near_j[keep])


FOREVER = 1 << 40  # stands for "before departure" / "after arrival" in step windows


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points (..., 3) to segments a-b (..., 3), broadcast."""
    ab = b - a
    denom = np.einsum("...k,...k->...", ab, ab)
    projection = np.einsum("...k,...k->...", points - a, ab)
    denom = np.broadcast_to(denom, projection.shape)
    t = np.divide(projection, denom, out=np.zeros(projection.shape), where=denom > 0)
    closest = a + np.clip(t, 0.0, 1.0)[..., None] * ab
    return np.linalg.norm(points - closest, axis=-1)


NEAR_PAIR_CHUNK_POINTS = 131072  # leg sample points whose pairs near_leg_pairs finds at once (one chunk up to ~5,000 drones)


def near_leg_pairs(start: np.ndarray, end: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Drone pairs (i < j) whose legs may pass within radius_m (a superset, from sampled leg points)."""
    length = np.linalg.norm(end - start, axis=1)
    counts = np.ceil(length / LEG_SAMPLE_SPACING_M).astype(np.int64) + 1
    owner = np.repeat(np.arange(len(start)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    fraction = (np.arange(owner.size) - first[owner]) / np.maximum(counts[owner] - 1, 1)
    points = start[owner] + fraction[:, None] * (end - start)[owner]
    # two legs within radius have samples within radius + spacing of each other; the points are
    # taken NEAR_PAIR_CHUNK_POINTS at a time in x order, each with the later points within reach
    # (its pairs with an own point are kept), so the sample pairs held at once stay bounded
    reach, n = radius_m + LEG_SAMPLE_SPACING_M, len(start)
    by_x = np.argsort(points[:, 0], kind="stable")
    x = points[by_x, 0]
    codes = [np.zeros(0, dtype=np.int64)]
    for first in range(0, len(by_x), NEAR_PAIR_CHUNK_POINTS):
        own = min(NEAR_PAIR_CHUNK_POINTS, len(by_x) - first)
        near = by_x[first : np.searchsorted(x, x[first + own - 1] + reach, side="right")]
        hits = cKDTree(points[near]).query_pairs(reach, output_type="ndarray")
        hits = hits[hits.min(axis=1) < own]
        a, b = owner[near[hits[:, 0]]], owner[near[hits[:, 1]]]
        keep = a != b
        codes.append(np.unique(np.minimum(a[keep], b[keep]) * n + np.maximum(a[keep], b[keep])))
    codes = np.unique(np.concatenate(codes))
    return codes // n, codes % n


NEAR_INTERVAL_CHUNK = 2048  # pairs per pass, so that the (pairs, samples, 3) temporaries stay in cache


def _near_interval(legs: Legs, drone: np.ndarray, other: np.ndarray, radius_m: float) -> np.ndarray:
    """(P, 2) metres along ``drone``'s leg, [first, last], within radius_m of ``other``'s leg.

    -inf / +inf mark an interval that includes the start / the end (the drone is near while it waits
    there); an empty interval has first > last.
    """
    parts = [_near_interval_chunk(legs, drone[k : k + NEAR_INTERVAL_CHUNK], other[k : k + NEAR_INTERVAL_CHUNK], radius_m)
             for k in range(0, len(drone), NEAR_INTERVAL_CHUNK)]
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def _near_interval_chunk(legs: Legs, drone: np.ndarray, other: np.ndarray, radius_m: float) -> np.ndarray:
    length = legs.length_m[drone]
    fraction = np.linspace(0.0, 1.0, NEAR_INTERVAL_SAMPLES)
    along = length[:, None] * fraction  # (P, M) metres
    points = legs.start[drone][:, None, :] + legs.direction[drone][:, None, :] * along[..., None]
    spacing = length / (NEAR_INTERVAL_SAMPLES - 1)
    distance = point_segment_distance(points, legs.start[other][:, None, :], legs.end[other][:, None, :])
    # distance to a segment is 1-Lipschitz along the leg, so samples within radius + spacing/2 cover the set
    near = distance < radius_m + 0.5 * spacing[:, None]
    any_near = near.any(axis=1)
    rows = np.arange(len(drone))
    first = along[rows, np.argmax(near, axis=1)] - spacing
    last = along[rows, NEAR_INTERVAL_SAMPLES - 1 - np.argmax(near[:, ::-1], axis=1)] + spacing
    first = np.where(first <= 0.0, -np.inf, first)
    last = np.where(last >= length, np.inf, last)
    return np.where(any_near[:, None], np.stack([first, last], axis=1), np.array([np.inf, -np.inf]))


def conflict_pairs(legs: Legs, radius_m: float) -> ConflictPairs:
    """Every pair of legs that pass within radius_m of each other, with the part of each leg near the other."""
    i, j = near_leg_pairs(legs.start, legs.end, radius_m)
    near_i = _near_interval(legs, i, j, radius_m)
    near_j = _near_interval(legs, j, i, radius_m)
    real = (near_i[:, 0] <= near_i[:, 1]) & (near_j[:, 0] <= near_j[:, 1])
    return ConflictPairs(i, j, near_i, near_j).subset(real)


def precedence_order(legs: Legs, pairs: ConflictPairs, radius_m: float, use_rules: bool = True) -> np.ndarray:
    """The order in which drones pick their delays: longest leg first, subject to the ordering rules.

    Rules (edges "a before b"): a drone whose leg passes over another's target fills its own target
    before that one is taken; a drone sitting on another's leg leaves before that one comes by.
    Where the rules form a cycle, which no order can satisfy, only the cycle's own edges are broken,
    in favour of its longest leg.
    """
    n = len(legs.start)
    before: list[np.ndarray] = []
    after: list[np.ndarray] = []
    if use_rules and len(pairs.i):
        for a, b in ((pairs.i, pairs.j), (pairs.j, pairs.i)):
            passes_target = point_segment_distance(legs.end[b], legs.start[a], legs.end[a]) < radius_m
            before.append(a[passes_target])
            after.append(b[passes_target])
            start_on_leg = point_segment_distance(legs.start[b], legs.start[a], legs.end[a]) < radius_m
            before.append(b[start_on_leg])
            after.append(a[start_on_leg])
    first = np.concatenate(before) if before else np.zeros(0, dtype=np.int64)
    second = np.concatenate(after) if after else np.zeros(0, dtype=np.int64)
    indegree = np.bincount(second, minlength=n)
    # edges inside a cycle (a strongly connected component) cannot all hold; the others can
    _, component = connected_components(csr_matrix((np.ones(len(first)), (first, second)), shape=(n, n)),
                                        directed=True, connection="strong")
    outside_indegree = np.bincount(second[component[first] != component[second]], minlength=n)
    order_by_edge = np.argsort(first, kind="stable")
    successors_start = np.searchsorted(first[order_by_edge], np.arange(n + 1))
    successors = second[order_by_edge]
    rank = np.argsort(np.lexsort((np.arange(n), -legs.length_m)))  # 0 = longest leg
    ready = [int(rank[d]) for d in np.flatnonzero(indegree == 0)]
    heapq.heapify(ready)
    by_rank = np.argsort(rank)
    done = np.zeros(n, dtype=bool)
    order = []
    while len(order) < n:
        if not ready:  # a cycle: release its longest leg, once everything before the cycle has gone
            free = np.flatnonzero(~done & (outside_indegree == 0))
            heapq.heappush(ready, int(rank[free].min()))
        drone = int(by_rank[heapq.heappop(ready)])
        if done[drone]:
            continue
        done[drone] = True
        order.append(drone)
        for succ in successors[successors_start[drone] : successors_start[drone + 1]]:
            indegree[succ] -= 1
            if component[succ] != component[drone]:
                outside_indegree[succ] -= 1
            if indegree[succ] == 0 and not done[succ]:
                heapq.heappush(ready, int(rank[succ]))
    return np.asarray(order, dtype=np.int64)


class ScheduleError(Exception):
    """No departure delay within the allowed range keeps ``drone`` clear of ``other``.

    ``searched``: the drones whose departures were searched before it gave up (Schedule.searched).
    """

    def __init__(self, drone: int, other: int, delay_s: float, searched: int = 0):
        super().__init__(drone, other, delay_s)
        self.drone, self.other, self.delay_s, self.searched = drone, other, delay_s, searched


def _clashing_owners(rel: np.ndarray, owner: np.ndarray, steps: np.ndarray, separation_m: float, reach_m: float) -> np.ndarray:
    """Owners (sorted, unique) of the segments between consecutive samples of relative tracks rel (k, 3), with the same owner, that come within separation_m.

    owner (k,) is non-decreasing, steps (k,) the samples' steps, increasing within an owner, and
    every owner has at least two samples. Between two samples more than one step apart the
    relative motion is affine (``_window_samples``), so that segment is exact too. A sample within
    separation_m decides its owner at once. Otherwise a one-step segment is measured exactly, as
    closest approach, only if an end is within reach_m (``_reach_m``): a segment of length q whose
    ends are both r or more away comes no closer than sqrt(r^2 - q^2 / 4), and q is at most twice
    the most a drone moves in one step. Longer segments are always measured.
    """
    if not len(owner):
        return owner
    squared = np.einsum("ij,ij->i", rel, rel)
    clashing = np.zeros(int(owner[-1]) + 1, dtype=bool)
    clashing[owner[squared < separation_m * separation_m]] = True
    near = (squared < reach_m * reach_m) & ~clashing[owner]
    same = owner[:-1] == owner[1:]
    segment = np.flatnonzero(same & ((near[:-1] | near[1:]) | ((steps[1:] - steps[:-1] > 1) & ~clashing[owner[1:]])))
    if len(segment):
        clashing[owner[segment[_closest_to_origin(rel[segment], rel[segment + 1]) < separation_m]]] = True
    return np.flatnonzero(clashing)


def _closest_to_origin(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """point_segment_distance(0, a, b) for segments a-b (k, 3), the same arithmetic without its broadcasting overhead."""
    ab = b - a
    denom = np.einsum("ij,ij->i", ab, ab)
    projection = np.einsum("ij,ij->i", -a, ab)
    t = np.divide(projection, denom, out=np.zeros(projection.shape), where=denom > 0)
    return np.linalg.norm(a + np.minimum(np.maximum(t, 0.0), 1.0)[:, None] * ab, axis=1)


def _reach_m(legs: Legs, separation_m: float) -> float:
    """The distance beyond which a sample and its neighbours cannot start a clash (see _clashing_owners)."""
    max_step_m = 1.01 * legs.limits.vmax_mps * legs.dt  # 1 % to spare over the fastest step
    return float(np.hypot(separation_m, max_step_m))


BEND_TOLERANCE_M = 1e-9  # a second difference of a profile below this is taken as straight (rounding only)


def _bend_intervals(row: np.ndarray) -> np.ndarray:
    """(2, 2) steps after departure [first, last] covering every step at which the profile ``row`` is not affine.

    Before departure the drone rests, after its arrival it rests on the target, and while it
    cruises its distance grows by the same amount every step: the samples are collinear there.
    Only the speeding up and the slowing down bend (one interval each; the same interval twice
    when the leg is too short to cruise).
    """
    padded = np.concatenate([[0.0], row, [row[-1]]])
    bends = np.flatnonzero(np.abs(padded[2:] - 2.0 * padded[1:-1] + padded[:-2]) > BEND_TOLERANCE_M)
    if not len(bends):
        return np.zeros((2, 2), dtype=np.int64)
    gaps = np.diff(bends)
    split = int(np.argmax(gaps)) if len(gaps) else 0
    if not len(gaps) or gaps[split] <= 1:
        return np.array([[bends[0], bends[-1]]] * 2, dtype=np.int64)
    return np.array([[bends[0], bends[split]], [bends[split + 1], bends[-1]]], dtype=np.int64)


def _window_samples(lo: np.ndarray, hi: np.ndarray, bends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owner, steps): for each window k, [lo[k], hi[k]] (steps, lo <= hi), its ends and the steps within bends[k] (B, 2).

    bends[k] are the absolute step intervals in which either drone of the pair may not move
    affinely; between two consecutive returned steps both drones move affinely, so their relative
    position does too, and the segment between the two samples is exactly what the sampled plan
    flies. This is what keeps the checks independent of how long a cruise lasts.
    """
    count = bends.shape[1] + 2
    first = np.empty((len(lo), count), dtype=np.int64)
    last = np.empty((len(lo), count), dtype=np.int64)
    first[:, 0], first[:, 1], last[:, 0], last[:, 1] = lo, hi, lo, hi
    first[:, 2:] = np.maximum(bends[..., 0], lo[:, None])
    last[:, 2:] = np.minimum(bends[..., 1], hi[:, None])
    # sort each window's intervals by their first step, then cut off what an earlier one already covers
    by_first = (np.argsort(first, axis=1, kind="stable") + np.arange(0, first.size, count)[:, None]).ravel()
    first = first.ravel()[by_first].reshape(-1, count)
    last = last.ravel()[by_first].reshape(-1, count)
    covered = np.maximum.accumulate(last, axis=1)
    first[:, 1:] = np.maximum(first[:, 1:], covered[:, :-1] + 1)
    lengths = np.maximum(last - first + 1, 0).ravel()
    owner = np.repeat(np.repeat(np.arange(len(lo)), count), lengths)
    start = np.cumsum(lengths) - lengths
    steps = np.repeat(first.ravel() - start, lengths) + np.arange(owner.size)
    return owner, steps


def _steps_window(profile: np.ndarray, interval_m: np.ndarray) -> np.ndarray:
    """(P, 2) steps after departure [first, last] while a drone on ``profile`` (k,) is inside interval_m (P, 2).

    One step of slack on each side covers the segments between samples; +-FOREVER for open ends.
    """
    window = np.empty(interval_m.shape, dtype=np.int64)
    window[:, 0] = np.searchsorted(profile, interval_m[:, 0], side="left") - 1
    window[:, 1] = np.searchsorted(profile, interval_m[:, 1], side="right")
    window[interval_m[:, 0] == -np.inf, 0] = -FOREVER
    window[interval_m[:, 1] == np.inf, 1] = FOREVER
    return window


def _duration_s(legs: Legs, drones, delay, target_s: float) -> np.ndarray:
    """Flight time of drones leaving ``delay`` steps late: stretched to arrive at target_s, never faster than possible."""
    return np.maximum(target_s - np.asarray(delay) * legs.dt, legs.fastest_s[drones])


def _row_key(legs: Legs, drone: int, duration_s: float) -> tuple[float, int]:
    return float(legs.length_m[drone]), round(duration_s / legs.dt * 64)


def _row(legs: Legs, drone: int, delay: int, target_s: float, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """Drone's profile (metres along its leg per step after departure, ending on arrival) when it leaves ``delay`` late, and its ``_bend_intervals``.

    Rows depend only on the leg's length and the stretched duration, so they are cached across
    delays, repair rounds and target exchanges (``Legs.to``).
    """
    duration_s = float(_duration_s(legs, drone, delay, target_s))
    key = _row_key(legs, drone, duration_s)
    cached = cache.get(key)
    if cached is None:
        steps = int(np.ceil(duration_s / legs.dt - 1e-9)) + 2
        row = legs.profile(np.array([drone]), np.array([duration_s]), steps)[0]
        cached = cache[key] = (row, _bend_intervals(row))
    return cached


PROFILE_BATCH = 256  # drones per batch when the undelayed rows are sampled together


def _fill_undelayed_rows(legs: Legs, target_s: float, cache: dict) -> None:
    """Sample every drone's undelayed row in a few vectorised batches (most drones never wait)."""
    n = len(legs.start)
    duration = _duration_s(legs, np.arange(n), 0, target_s)
    missing = np.array([d for d in range(n) if _row_key(legs, d, float(duration[d])) not in cache], dtype=np.int64)
    for first in range(0, len(missing), PROFILE_BATCH):
        drones = missing[first : first + PROFILE_BATCH]
        steps = int(np.ceil(duration[drones].max(initial=0.0) / legs.dt - 1e-9)) + 2
        rows = legs.profile(drones, duration[drones], steps)
        for d, row in zip(drones.tolist(), rows):
            length = int(np.ceil(duration[d] / legs.dt - 1e-9)) + 2
            key = _row_key(legs, d, float(duration[d]))
            if key not in cache:
                cache[key] = (row[:length], _bend_intervals(row[:length]))


def _clamp(steps: np.ndarray, last: int) -> np.ndarray:
    """steps clipped to [0, last] (np.clip's own overhead is several times this on the short arrays here)."""
    return np.minimum(np.maximum(steps, 0), last)


def _leg_positions(legs: Legs, drones: np.ndarray | int, along: np.ndarray) -> np.ndarray:
    """(k, 3) positions of drones[k] (or of one drone) along[k] metres along their legs (exactly on the target at the end)."""
    moving = legs.start[drones] + legs.direction[drones] * along[:, None]
    arrived = along >= legs.length_m[drones]
    moving[arrived] = legs.end[drones] if np.ndim(drones) == 0 else legs.end[drones[arrived]]
    return moving


@dataclass
class Schedule:
    """Per drone: departure delay (steps) and metres along its leg at every absolute step (n, steps)."""

    delay: np.ndarray
    profile: np.ndarray
    blocker: np.ndarray  # the drone that made each one wait (-1: none)
    searched: int = 0  # drones whose departure was searched (the others were kept from a Reuse)

    @property
    def arrival(self) -> np.ndarray:
        """Step at which each drone reaches its target."""
        return (self.profile < self.profile[:, -1:]).sum(axis=1)

    def positions_flat(self, legs: Legs, drones: np.ndarray | int, steps: np.ndarray) -> np.ndarray:
        """(k, 3) positions of drones[k] (or of one drone) at absolute steps[k]."""
        width = self.profile.shape[1]
        local = _clamp(steps, width - 1)
        along = self.profile[drones][local] if np.ndim(drones) == 0 else self.profile.ravel()[drones * width + local]
        return _leg_positions(legs, drones, along)

    def positions(self, legs: Legs, drones: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """(len(steps), len(drones), 3) positions at absolute steps."""
        local = np.clip(steps, 0, self.profile.shape[1] - 1)
        along = self.profile[drones[None, :], local[:, None]]
        moving = legs.start[drones][None] + legs.direction[drones][None] * along[..., None]
        arrived = along >= legs.length_m[drones][None, :]
        return np.where(arrived[..., None], legs.end[drones][None], moving)  # exactly on target


def _first_clash(schedule: Schedule, legs: Legs, drone: int, others, lo, hi, bends,
                 separation_m: float) -> int:
    """The first of ``others`` that comes within separation_m of ``drone`` in its window [lo, hi] (steps), or -1.

    All windows are checked in one pass: their samples (``_window_samples``; bends (k, B, 2) are
    the absolute steps where either drone of each pair bends) are laid end to end, and the closest
    approach is taken on each segment between consecutive samples of the same pair.
    ``schedule.profile`` holds the drones already scheduled and the drone's own try.
    """
    pairs = np.flatnonzero(lo <= hi)
    if not len(pairs):
        return -1
    owner, steps = _window_samples(lo[pairs], hi[pairs] + 1, bends[pairs])  # hi + 1 closes the last segment
    rel = schedule.positions_flat(legs, drone, steps) - schedule.positions_flat(legs, others[pairs][owner], steps)
    bad = _clashing_owners(rel, owner, steps, separation_m, _reach_m(legs, separation_m))
    return int(others[pairs[bad.min()]]) if len(bad) else -1


SKIP_BATCH = 16  # at most this many departures are tried at once against the drone that blocked the last try


def _first_clear_departure(schedule: Schedule, legs: Legs, other: int, own_window: np.ndarray, their_window: np.ndarray,
                           other_end: int, drone: int, row: np.ndarray, my_end: int, own_bends: np.ndarray,
                           their_bends: np.ndarray, departures: np.ndarray, separation_m: float) -> int:
    """Index into ``departures`` (steps) of the first at which ``drone``, flying its profile ``row``, keeps clear of ``other``; -1 if none.

    The same check as _first_clash for one pair, for many departures at once (the track is the same
    for all of them, so only its shift changes). row: metres along the leg per step after
    departure, ending on arrival at step my_end; own_window: [first, last] steps after departure
    near ``other``; own_bends (2, 2) steps after departure, their_bends (2, 2) absolute steps
    (``_bend_intervals``).
    """
    lo = np.maximum(np.maximum(own_window[0] + departures, their_window[0]), 0)
    hi = np.minimum(np.minimum(own_window[1] + departures, their_window[1]), np.maximum(my_end + departures, other_end) + 1)
    live = np.flatnonzero(lo <= hi)
    if not len(live):
        return 0
    bends = np.concatenate([own_bends[None] + departures[live, None, None], np.broadcast_to(their_bends, (len(live), 2, 2))], axis=1)
    owner, steps = _window_samples(lo[live], hi[live] + 1, bends)
    shifted = departures[live][owner]
    rel = _leg_positions(legs, drone, row[_clamp(steps - shifted, len(row) - 1)]) - schedule.positions_flat(legs, other, steps)
    clashing = np.zeros(len(departures), dtype=bool)
    clashing[live[_clashing_owners(rel, owner, steps, separation_m, _reach_m(legs, separation_m))]] = True
    clear = np.flatnonzero(~clashing)
    return int(clear[0]) if len(clear) else -1


@dataclass
class Reuse:
    """A schedule made before (of the same drones and starts), for an exact incremental reschedule.

    ``changed``: the drones whose legs differ from that schedule's (e.g. the two that exchanged
    targets). A drone keeps its departure without a search when its leg and its conflict pairs are
    unchanged, the same partners are scheduled before it, and each of those leaves as before:
    the search would see the same tracks and find the same departure and blocker.
    """

    schedule: Schedule
    order: np.ndarray
    pairs: ConflictPairs
    changed: np.ndarray

    def untouched(self, pairs: ConflictPairs, n: int) -> np.ndarray:
        """(n,) bool: drones not changed, in no conflict pair (old or new) with a changed drone, and
        in no new pair with an old partner of one (a wider margin than exactness needs)."""
        touched = np.zeros(n, dtype=bool)
        touched[self.changed] = True
        for i, j in ((self.pairs.i, self.pairs.j), (pairs.i, pairs.j)):
            hit = touched[i] | touched[j]
            touched[i[hit]] = touched[j[hit]] = True
        return ~touched


def schedule_departures(
    legs: Legs,
    pairs: ConflictPairs,
    order: np.ndarray,
    separation_m: float,
    target_s: float,
    delay_step: int,
    max_delay: int,
    earliest: np.ndarray | None = None,
    reuse: Reuse | None = None,
) -> Schedule:
    """Delays (steps) and stretched profiles so that every conflict pair keeps separation_m.

    Each drone, in ``order``, tries departures 0, delay_step, ... max_delay steps late; for each it
    flies its leg stretched to arrive at ``target_s`` if it can (drones that fly in step, like CAPT's
    shared profile, rarely meet), else as fast as it can. It takes the first departure that keeps it
    clear of every drone scheduled before it, at the samples and between them.
    ``earliest`` (n,) steps, optional: no drone leaves before it (a search can push a drone later
    to let another one pass first). ``reuse``, optional: an earlier schedule whose departures are
    kept where nothing a drone's search depends on has changed (``Reuse``); the result is the
    same as without it, with fewer checks.
    Raises ScheduleError naming the first drone that finds none.
    """
    n = len(legs.start)
    dt = legs.dt
    rows_cache = legs.__dict__.setdefault("_rows_cache", {})
    _fill_undelayed_rows(legs, target_s, rows_cache)
    horizon = int(np.ceil(max(target_s, float(legs.fastest_s.max(initial=0.0))) / dt)) + max_delay + 2
    delay = np.zeros(n, dtype=np.int64)
    profile = np.zeros((n, horizon))
    schedule = Schedule(delay, profile, np.full(n, -1, dtype=np.int64))
    scheduled = np.zeros(n, dtype=bool)
    # conflict pairs in both directions; row r and its mirror r +- P describe the same pair
    count = len(pairs.i)
    drone = np.concatenate([pairs.i, pairs.j])
    other = np.concatenate([pairs.j, pairs.i])
    own_interval = np.concatenate([pairs.near_i, pairs.near_j])
    mirror = np.concatenate([np.arange(count, 2 * count), np.arange(count)])
    window = np.zeros((2 * count, 2), dtype=np.int64)  # absolute steps, filled once a drone is scheduled
    end_step = np.zeros(n, dtype=np.int64)
    bend_steps = np.zeros((n, 2, 2), dtype=np.int64)  # absolute steps where each scheduled drone's motion bends
    by_drone = np.argsort(drone, kind="stable")
    bounds = np.searchsorted(drone[by_drone], np.arange(n + 1))
    if reuse is not None:
        untouched = reuse.untouched(pairs, n)
        same_leg = ~np.isin(np.arange(n), reuse.changed)
        old_position = np.empty(n, dtype=np.int64)
        old_position[reuse.order] = np.arange(n)
        as_before = np.zeros(n, dtype=bool)  # scheduled, on the same leg and leaving as in reuse.schedule
    for d in order:
        rows = by_drone[bounds[d] : bounds[d + 1]]
        done_rows = rows[scheduled[other[rows]]]
        others = other[done_rows]
        their = window[mirror[done_rows]]
        blocker = -1
        m = 0 if earliest is None else int(earliest[d])
        kept = (reuse is not None and untouched[d] and m in (0, int(reuse.schedule.delay[d]))
                and np.array_equal(old_position[other[rows]] < old_position[d], scheduled[other[rows]])
                and bool(as_before[others].all()))
        if kept:  # the search would find the same departure; a search from that departure on meets no blocker
            blocker = int(reuse.schedule.blocker[d]) if m == 0 else -1
            m = int(reuse.schedule.delay[d])
            row, bends = _row(legs, d, m, target_s, rows_cache)
            my_end = m + int(np.count_nonzero(row < row[-1]))
            profile[d, m : m + len(row)] = row
            profile[d, m + len(row) :] = row[-1]
            delay[d] = m
        schedule.searched += not kept
        while not kept:
            if m > max_delay:
                raise ScheduleError(int(d), blocker, m * dt, schedule.searched + 1)
            row, bends = _row(legs, d, m, target_s, rows_cache)
            pair_bends = np.concatenate([np.broadcast_to(bends + m, (len(others), 2, 2)), bend_steps[others]], axis=1)
            mine = _steps_window(row, own_interval[done_rows]) + m
            lo = np.maximum(np.maximum(mine[:, 0], their[:, 0]), 0)
            my_end = m + int(np.count_nonzero(row < row[-1]))
            hi = np.minimum(np.minimum(mine[:, 1], their[:, 1]), np.maximum(my_end, end_step[others]) + 1)
            profile[d, :m] = 0.0
            profile[d, m : m + len(row)] = row
            profile[d, m + len(row) :] = row[-1]
            delay[d] = m
            # the drone that blocked the last try usually blocks this one too: check it alone first
            last = others == blocker
            clash = (_first_clash(schedule, legs, d, others[last], lo[last], hi[last], pair_bends[last], separation_m)
                     if blocker >= 0 else -1)
            if clash < 0:
                clash = _first_clash(schedule, legs, d, others, lo, hi, pair_bends, separation_m)
            if clash < 0:
                break
            blocker = clash
            m += delay_step
            if target_s <= 0:  # the row does not change with the delay: skip the departures the blocker rules out
                j = int(np.flatnonzero(others == blocker)[0])
                own_window = _steps_window(row, own_interval[done_rows[j]][None])[0]
                batch = 1
                while m <= max_delay:
                    batch = min(2 * batch, SKIP_BATCH)  # most waits are short: try few departures first
                    departures = np.arange(m, min(m + batch * delay_step, max_delay + 1), delay_step)
                    k = _first_clear_departure(schedule, legs, blocker, own_window, their[j], int(end_step[blocker]),
                                               d, row, my_end - int(delay[d]), bends, bend_steps[blocker],
                                               departures, separation_m)
                    if k >= 0:
                        m = int(departures[k])
                        break
                    m = int(departures[-1]) + delay_step
        end_step[d] = my_end
        bend_steps[d] = bends + m
        schedule.blocker[d] = blocker
        window[rows] = _steps_window(row, own_interval[rows]) + m
        scheduled[d] = True
        if reuse is not None:
            as_before[d] = same_leg[d] and m == reuse.schedule.delay[d]
    return schedule
