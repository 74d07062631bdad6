"""Seeded generator of formation pairs the planner was never tuned on.

``formation_pair(n, seed) -> FormationPair``: two formations of n drones, each a shape from
``SHAPES`` (3D primitives, point masks, text) at its own spacing (2.6 m up, sparse ones 1.6-2.4x
wider), turned by its own random rotation, placed with a random offset between them (a short
move of a few metres, a medium one, or a very long one of 80-160 m). One pair in five is a
"same shape" pair: the end is the start formation, rescaled by 1-1.3x, turned by 15-75 degrees
about a random axis and shifted a few metres (a dense lattice turned by 37 degrees is one).

The same (n, seed) always gives the same pair (numpy's PCG64 seeded with [n, seed]). Tune on one
seed range, report on another: ``SEED_SETS``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from planner import formations as F

MIN_SPACING_M = 2.6
SEED_SETS = {"A": 0, "B": 100_000, "C": 200_000}  # A: tuning; B: reporting; C: held out (first seed of each set)
ALTITUDE_M = 50.0  # formations are centred about here; the lowest point stays above FLOOR_M
FLOOR_M = 5.0


@dataclass(frozen=True)
class FormationPair:
    """start, end: (n, 3) metres ENU; ``name`` says what was drawn, e.g. 'torus 2.71 m -> text 2.93 m, 142 m'."""

    start: np.ndarray
    end: np.ndarray
    name: str


def _nearest_spacing(points: np.ndarray) -> float:
    return float(cKDTree(points).query(points, k=2)[0][:, 1].min())


def _to_spacing(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """points centred on the origin and scaled so that the closest pair is exactly spacing_m (a hair over)."""
    points = points - points.mean(axis=0)
    return points * (spacing_m * (1 + 1e-9) / _nearest_spacing(points))


def _torus(n: int, rng: np.random.Generator) -> np.ndarray:
    ratio = rng.uniform(2.0, 4.0)  # major over minor radius
    minor = max(6, round(math.sqrt(n / ratio)))
    major = math.ceil(n / minor)
    k = np.arange(n)
    u = 2 * math.pi * (k // minor) / major
    v = 2 * math.pi * (k % minor) / minor + 0.5 * (k // minor)
    return np.column_stack([(ratio + np.cos(v)) * np.cos(u), (ratio + np.cos(v)) * np.sin(u), np.sin(v)])


def _stacked_discs(n: int, rng: np.random.Generator) -> np.ndarray:
    """Horizontal discs (hexagonal-ish sunflower fill) stacked one unit apart."""
    layers = int(rng.integers(2, 7))
    per = np.full(layers, n // layers)
    per[: n % layers] += 1
    parts = []
    for layer, count in enumerate(per):
        k = np.arange(count) + 0.5
        r = np.sqrt(k / count) * math.sqrt(count) * 0.53
        phi = k * math.pi * (3 - math.sqrt(5)) + layer
        parts.append(np.column_stack([r * np.cos(phi), r * np.sin(phi), np.full(count, float(layer))]))
    return np.vstack(parts)


def _cylinder(n: int, rng: np.random.Generator) -> np.ndarray:
    per_ring = max(8, int(math.sqrt(n) * rng.uniform(0.6, 1.4)))
    k = np.arange(n)
    radius = 1.0 / (2.0 * math.sin(math.pi / per_ring))
    phi = 2 * math.pi * (k % per_ring) / per_ring + 0.5 * (k // per_ring) * (2 * math.pi / per_ring)
    return np.column_stack([radius * np.cos(phi), radius * np.sin(phi), (k // per_ring).astype(float)])


def _box_lattice(n: int, rng: np.random.Generator) -> np.ndarray:
    """The first n points of a cubic lattice of random aspect (a slab, a bar or a cube)."""
    aspect = rng.uniform(0.3, 1.0, size=3)
    scale = (n / aspect.prod()) ** (1 / 3)
    sides = np.maximum(1, np.ceil(aspect * scale)).astype(int)
    while sides.prod() < n:
        sides[np.argmin(sides)] += 1
    grid = np.indices(sides).reshape(3, -1).T.astype(np.float64)
    return grid[np.argsort(np.linalg.norm(grid - grid.mean(axis=0), axis=1), kind="stable")[:n]]


def _random_mask(n: int, rng: np.random.Generator) -> np.ndarray:
    """A random star, ellipse or ring as a point mask: n cells of a square grid inside the shape."""
    kind = rng.choice(["star", "ellipse", "ring", "heart"])
    shape = rng.uniform(0.3, 0.6)  # the ring's inner radius, the ellipse's minor axis, the star's arms
    side = int(math.ceil(math.sqrt(n * 2))) + 4
    while True:
        cells = _mask_cells(kind, shape, side)
        if len(cells) >= n:
            break
        side = math.ceil(side * 1.2)
    # the n cells nearest the shape's centre, ties broken at random: a filled figure, not a sprinkle
    order = np.lexsort((rng.random(len(cells)), np.linalg.norm(cells - cells.mean(axis=0), axis=1)))
    cells = cells[np.sort(order[:n])]
    return np.column_stack([cells[:, 1], np.zeros(n), -cells[:, 0]])


def _mask_cells(kind: str, shape: float, side: int) -> np.ndarray:
    """(k, 2) row, column of the cells of a side x side grid inside the named shape."""
    y, x = (np.indices((side, side)) - (side - 1) / 2) / (side / 2)
    r, phi = np.hypot(x, y), np.arctan2(y, x)
    if kind == "star":
        inside = r < 0.5 + 0.45 * np.cos(round(shape * 12) * phi / 2) ** 2
    elif kind == "ellipse":
        inside = x**2 + (y / (shape + 0.4)) ** 2 < 0.95
    elif kind == "ring":
        inside = (r > shape) & (r < 0.95)
    else:
        inside = (x**2 + (1.2 * y - np.sqrt(np.abs(x))) ** 2) < 0.9
    return np.argwhere(inside).astype(np.float64)


def _text(n: int, rng: np.random.Generator) -> np.ndarray:
    """Random letters in the built-in 5x7 font, each pixel a k x k block, n of the lit cells."""
    letters = "".join(rng.choice(list("ABCDEFGHKMNOPRSTWXZ0123456789"), size=int(rng.integers(2, 6))))
    mask = F.text_mask(letters)
    block = max(1, math.ceil(math.sqrt(n / mask.sum())))
    while np.kron(mask, np.ones((block, block), dtype=bool)).sum() < n:
        block += 1
    big = np.kron(mask, np.ones((block, block), dtype=bool))
    cells = np.argwhere(big).astype(np.float64)
    keep = np.sort(rng.choice(len(cells), size=n, replace=False))
    return np.column_stack([cells[keep, 1], np.zeros(n), -cells[keep, 0]])


SHAPES = {
    "sphere": lambda n, rng: F.sphere(n, 1.0),
    "helix": lambda n, rng: F.helix(n, 1.0, turns=max(1, round(math.sqrt(n) * rng.uniform(0.2, 0.8)))),
    "torus": _torus,
    "stacked discs": _stacked_discs,
    "cylinder": _cylinder,
    "lattice": _box_lattice,
    "hover grid": lambda n, rng: F.takeoff_grid(n, 1.0),
    "mask": _random_mask,
    "text": _text,
}


def _spacing(rng: np.random.Generator, sparse: bool) -> float:
    dense = MIN_SPACING_M + rng.exponential(0.25)
    return dense * rng.uniform(1.6, 2.4) if sparse else dense


def _rotation(rng: np.random.Generator) -> np.ndarray:
    """A random rotation: upright shapes mostly turned about the vertical, sometimes tilted anyhow."""
    if rng.random() < 0.5:
        return Rotation.from_euler("z", rng.uniform(0, 360), degrees=True).as_matrix()
    return Rotation.random(random_state=rng).as_matrix()


def _offset(rng: np.random.Generator) -> np.ndarray:
    kind = rng.random()
    distance = rng.uniform(0, 6) if kind < 0.4 else rng.uniform(10, 50) if kind < 0.75 else rng.uniform(80, 160)
    direction = rng.normal(size=3)
    direction[2] *= 0.3  # long moves are mostly horizontal
    return distance * direction / np.linalg.norm(direction)


def _place(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    placed = points + centre
    placed[:, 2] += max(0.0, FLOOR_M - placed[:, 2].min())
    return placed


def formation_pair(n: int, seed: int) -> FormationPair:
    """The pair of n-drone formations drawn from ``seed`` (see the module docstring)."""
    rng = np.random.Generator(np.random.PCG64([n, seed]))
    names = list(SHAPES)
    centre = np.array([0.0, 0.0, ALTITUDE_M])
    first = names[int(rng.integers(len(names)))]
    sparse_start = rng.random() < 0.3
    start_spacing = _spacing(rng, sparse_start)
    start = _to_spacing(SHAPES[first](n, rng), start_spacing) @ _rotation(rng).T
    if rng.random() < 0.2:
        angle = rng.uniform(15, 75) * rng.choice([-1, 1])
        axis = rng.normal(size=3)
        if rng.random() < 0.6:
            axis = np.array([0.0, 0.0, 1.0])
        turn = Rotation.from_rotvec(np.radians(angle) * axis / np.linalg.norm(axis)).as_matrix()
        scale = 1.0 if rng.random() < 0.5 else rng.uniform(1.0, 1.3)
        shift = rng.uniform(-6, 6, size=3)
        end = (start * scale) @ turn.T
        name = f"{first} {start_spacing:.2f} m turned {angle:.0f} deg x{scale:.2f}, shifted {np.linalg.norm(shift):.1f} m"
        return FormationPair(_place(start, centre), _place(end, centre + shift), name)
    second = names[int(rng.integers(len(names)))]
    end_spacing = _spacing(rng, not sparse_start and rng.random() < 0.15)
    end = _to_spacing(SHAPES[second](n, rng), end_spacing) @ _rotation(rng).T
    offset = _offset(rng)
    name = f"{first} {start_spacing:.2f} m -> {second} {end_spacing:.2f} m, {np.linalg.norm(offset):.0f} m away"
    return FormationPair(_place(start, centre), _place(end, centre + offset), name)
