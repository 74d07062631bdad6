"""Moving a whole formation as one body: turn, shift and expand it, which never brings two drones closer.

Every drone follows p_i(s) = c0 + s (c1 - c0) + (1 + (k - 1) s) R(s theta) (x_i - c0), s from 0 to 1,
where c0 is the formation's centroid, R(phi) the rotation by phi about one axis through it, and
k >= 1 the final scale. The distance of two drones is (1 + (k - 1) s) |x_i - x_j|: it never
shrinks, so a formation that keeps the separation keeps it all the way (a curved, distance-
preserving path where straight legs with delays cannot help, e.g. a dense lattice turned by 37
degrees). s(t) is a jerk-limited rest-to-rest S-curve; the drone farthest from the axis sets its
duration, which is stretched until the sampled speed, acceleration and jerk of every drone are
within the limits (finite differences as planner.verify takes them).

``registered_rotation`` finds the turn that best lays one formation onto the other (a search over
angles about the vertical and the principal axes, refined by Kabsch fits on nearest neighbours).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from planner.limits import Limits
from planner.profiles import shared_profile

REGISTRATION_SAMPLE = 600  # drones used to score a candidate turn (a seeded subset above this)
REGISTRATION_STEP_DEG = 3.0  # spacing of the candidate angles about each axis
RANDOM_TURNS = 2000  # candidate turns about any axis (seeded)
SCORE_SAMPLE = 120  # drones that score every candidate
REFINED = 6  # best candidates refined
LOCAL_SPREADS_DEG = (8.0, 3.0, 1.0)  # local search around each refined candidate
LOCAL_TURNS = 150  # candidates per local search step
REFINE_ROUNDS = 10  # Kabsch fits on nearest neighbours per refined candidate
PATH_SAMPLES = 65  # points of s on which the longest path is measured


def _kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rotation R (3, 3) minimising sum |R source_k - target_k|^2 (both centred)."""
    u, _, vt = np.linalg.svd(source.T @ target)
    sign = np.sign(np.linalg.det(u @ vt)) or 1.0
    return (u @ np.diag([1.0, 1.0, sign]) @ vt).T


def registered_rotation(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, float]:
    """(R (3, 3), RMS residual m): the turn about the start's centroid that best lays start onto end, shapes centred.

    Candidates: the start's principal axes laid onto the end's, every REGISTRATION_STEP_DEG about
    the vertical and about the start's principal axes, and RANDOM_TURNS turns spread over all; the best REFINED are refined by Kabsch
    fits on nearest neighbours. The residual is the root mean square distance from each turned
    start point to its nearest end point.
    """
    source = start - start.mean(axis=0)
    target = end - end.mean(axis=0)
    rng = np.random.default_rng(0)
    if len(source) > REGISTRATION_SAMPLE:
        source = source[rng.choice(len(source), REGISTRATION_SAMPLE, replace=False)]
    tree = cKDTree(target)
    axes = np.linalg.eigh(source.T @ source)[1].T  # rows: principal axes, by growing extent
    end_axes = np.linalg.eigh(target.T @ target)[1].T
    angles = np.radians(np.arange(-180.0, 180.0, REGISTRATION_STEP_DEG))
    about_axes = [Rotation.from_rotvec(np.outer(angles, axis)).as_matrix() for axis in [np.array([0.0, 0, 1]), *axes]]
    # principal axes laid onto principal axes (exact for a shape whose axes are distinct), each sign choice
    signs = np.array([[a, b, a * b * np.linalg.det(end_axes) * np.linalg.det(axes)] for a in (1, -1) for b in (1, -1)])
    aligned = np.einsum("ji,rj,jk->rik", end_axes, signs, axes)
    rotations = np.concatenate([aligned, *about_axes, Rotation.random(RANDOM_TURNS, random_state=rng).as_matrix()])
    probe = source[rng.choice(len(source), min(SCORE_SAMPLE, len(source)), replace=False)]

    cap_m = 2.0 * float(np.median(tree.query(target[: SCORE_SAMPLE], k=2)[0][:, 1])) if len(target) > 1 else 1.0

    def score(candidates: np.ndarray) -> np.ndarray:
        """Mean squared distance to the nearest end point, each capped at cap_m (a capped query is several times faster)."""
        turned = np.einsum("rij,kj->rki", candidates, probe).reshape(-1, 3)
        distance = np.minimum(tree.query(turned, distance_upper_bound=cap_m)[0], cap_m)
        return (distance**2).reshape(len(candidates), -1).mean(axis=1)

    refined = []
    for candidate in rotations[np.argsort(score(rotations))[:REFINED]]:
        for spread_deg in LOCAL_SPREADS_DEG:  # a local search around the candidate, narrowing
            nudges = Rotation.from_rotvec(rng.normal(size=(LOCAL_TURNS, 3)) * np.radians(spread_deg)).as_matrix()
            local = np.concatenate([candidate[None], np.einsum("rij,jk->rik", nudges, candidate)])
            candidate = local[int(np.argmin(score(local)))]
        for _ in range(REFINE_ROUNDS):
            _, nearest = tree.query(source @ candidate.T)
            candidate = _kabsch(source, target[nearest])
        residual = float(np.sqrt((tree.query(source @ candidate.T)[0] ** 2).mean()))
        refined.append((round(residual, 2), Rotation.from_matrix(candidate).magnitude(), residual, candidate))
    _, _, residual, best = min(refined, key=lambda r: r[:2])  # of equally good fits (symmetric shapes), the smallest turn
    return best, residual


def similarity_motion(start: np.ndarray, centre_to: np.ndarray, rotation: np.ndarray, scale: float,
                      limits: Limits, dt: float) -> np.ndarray:
    """(steps, n, 3) metres: start (n, 3) turned by ``rotation`` (3, 3), expanded by ``scale`` >= 1, its centroid moved to centre_to.

    Rest to rest, within ``limits`` (speed, acceleration, jerk) at the samples; the final row is
    exactly the moved formation.
    """
    if scale < 1:
        raise ValueError(f"similarity_motion: scale must be at least 1, got {scale}")
    centre = start.mean(axis=0)
    relative = start - centre
    rotvec = Rotation.from_matrix(rotation).as_rotvec()
    theta = float(np.linalg.norm(rotvec))
    axis = rotvec / theta if theta > 0 else np.array([0.0, 0.0, 1.0])
    shift = np.asarray(centre_to, dtype=np.float64) - centre
    reach_m = _longest_path_m(relative, shift, axis, theta, scale)
    if reach_m <= 0:
        return start[None].copy()
    return shared_profile(lambda s: _at(relative, centre, shift, axis, theta, scale, s), reach_m, limits, dt)


def _longest_path_m(relative, shift, axis, theta, scale) -> float:
    """The longest drone path (metres) of the motion, measured on PATH_SAMPLES points of s: the profile's first try."""
    s = np.linspace(0.0, 1.0, PATH_SAMPLES)
    turns = Rotation.from_rotvec(np.outer(s * theta, axis)).as_matrix()
    points = np.einsum("tij,nj->tni", turns, relative) * (1.0 + (scale - 1.0) * s)[:, None, None] + (s[:, None] * shift)[:, None]
    return float(np.linalg.norm(np.diff(points, axis=0), axis=2).sum(axis=0).max(initial=0.0))


def _at(relative, centre, shift, axis, theta, scale, s: np.ndarray) -> np.ndarray:
    """(len(s), n, 3) the moved formation at each s."""
    turns = Rotation.from_rotvec(np.outer(s * theta, axis)).as_matrix()  # (steps, 3, 3)
    sigma = 1.0 + (scale - 1.0) * s
    moved = np.einsum("tij,nj->tni", turns, relative) * sigma[:, None, None]
    return moved + (centre + s[:, None] * shift)[:, None, :]

