"""A whole show: takeoff row by row, a sequence of formations with holds and colours, return and landing.

The show YAML (see config/shows/demo.yaml) is validated once; errors are one line naming the key.
Drone k takes off from ``takeoff[k]`` and lands there again. Transitions between formations are
planned in parallel with scheduled-lines, by a ``concurrent.futures`` executor (a local process
pool, one process per core, unless the caller passes another, e.g. a Dask cluster's). Each drone
lands on its own spot: either it flies straight to above it (staged at its formation height less
one drop) and descends, or, where scheduled-lines finds no such plan, the drones return to the
takeoff grid with a free assignment and the layered reshuffle (planner.reshuffle) brings them to
their spots; the shorter of the two is kept. Each drone shows its target's colour, fading linearly during a
transition. The whole trajectory is verified against the limits before it is returned.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import zlib
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import formations
from planner.config import PlannerConfig, load_planner_config
from planner.errors import InputError
from planner.yaml_input import read_yaml
from planner.reshuffle import land_on_spots, land_when_clear, straight_moves
from planner.scheduled import NoValidPlanError, plan_scheduled, planning_limits
from planner.verify import verify_plan

GENERATORS = {
    "sphere": formations.sphere,
    "ring": formations.ring,
    "helix": formations.helix,
    "cube_lattice": formations.cube_lattice,
    "takeoff_grid": formations.takeoff_grid,
}
DEFAULT_ORIGIN = {"lat": 47.397742, "lon": 8.545594, "alt": 488.0, "heading_deg": 0.0}  # open field, PX4 SITL home
DEFAULT_POLICY = {"abort": "land", "allow_exclude": False, "rtk_required": True, "countdown_s": 10.0, "rtk_loss": "hold"}
POLICY_CHOICES = {"abort": ("land", "hold"), "rtk_loss": ("continue", "hold")}
GROUND_COLOR = (32, 32, 32)
LAYER_MARGIN_M = 0.1  # reshuffle layers are the separation plus this apart (3 m before: 500 drones 110.9 -> 106.8 s)


class ShowError(InputError):
    """A show YAML is unusable; the message names the file and the key."""


@dataclass
class ShowPlan:
    """A planned show. positions (steps, n, 3) float64 metres in the show frame; colors (steps, n, 3) uint8.

    takeoff (n, 3): drone k's spot on the ground; origin (lat_deg, lon_deg, alt_m); phases: (name,
    t_start_s, t_end_s); time 0 is the GPS start time. report: the whole-show verification (ok,
    violations, figures) and each transition's own figures (transitions).
    """

    name: str
    show_id: int
    dt: float
    positions: np.ndarray
    colors: np.ndarray
    takeoff: np.ndarray
    origin: tuple[float, float, float]
    heading_deg: float
    phases: list[tuple[str, float, float]]
    policy: dict
    report: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return (self.positions.shape[0] - 1) * self.dt


@dataclass
class _FormationSpec:
    name: str
    points: np.ndarray
    colors: np.ndarray
    hold_s: float


# ---- YAML validation -------------------------------------------------------------------------


def _number(where: str, key: str, value, minimum: float = 0.0, strict: bool = False) -> float:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if not ok or value < minimum or (strict and value == minimum):
        relation = ">" if strict else ">="
        raise ShowError(f"{where}: {key}: must be a number {relation} {minimum:g}, got {value!r}")
    return float(value)


def _mapping(where: str, key: str, value) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ShowError(f"{where}: {key}: must be a mapping")
    return value


def _known(where: str, prefix: str, section: dict, known) -> None:
    unknown = sorted(set(section) - set(known), key=str)
    if unknown:
        raise ShowError(f"{where}: {prefix}{unknown[0]}: unknown key (known: {', '.join(known)})")


def _color(where: str, key: str, value) -> np.ndarray:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 3
        or not all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 255 for c in value)
    ):
        raise ShowError(f"{where}: {key}: must be [r, g, b] with integers 0-255, got {value!r}")
    return np.asarray(value, dtype=np.uint8)


def _vector(where: str, key: str, value) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ShowError(f"{where}: {key}: must be [x, y, z] in metres, got {value!r}")
    return tuple(_number(where, f"{key}[{k}]", v, minimum=-math.inf) for k, v in enumerate(value))


def validate_policy(where: str, raw) -> dict:
    """The ``policy:`` section with defaults filled in (abort, allow_exclude, rtk_required, countdown_s, rtk_loss)."""
    raw = _mapping(where, "policy", raw)
    _known(where, "policy.", raw, DEFAULT_POLICY)
    policy = dict(DEFAULT_POLICY)
    for key, value in raw.items():
        if key in POLICY_CHOICES:
            if value not in POLICY_CHOICES[key]:
                raise ShowError(f"{where}: policy.{key}: must be one of {', '.join(POLICY_CHOICES[key])}, got {value!r}")
        elif key == "countdown_s":
            value = _number(where, "policy.countdown_s", value)
        elif not isinstance(value, bool):
            raise ShowError(f"{where}: policy.{key}: must be true or false, got {value!r}")
        policy[key] = value
    return policy


def _formation(where: str, index: int, raw, n: int, base_dir: Path) -> _FormationSpec:
    key = f"formations[{index}]"
    raw = _mapping(where, key, raw)
    _known(where, f"{key}.", raw, ("name", "file", "generator", "params", "hold_s", "color"))
    if ("file" in raw) == ("generator" in raw):
        raise ShowError(f"{where}: {key}: needs exactly one of 'file' or 'generator'")
    name = str(raw.get("name", raw.get("generator", raw.get("file"))))
    hold_s = _number(where, f"{key}.hold_s", raw.get("hold_s", 2.0))
    color = _color(where, f"{key}.color", raw.get("color", [255, 255, 255]))
    if "generator" in raw:
        generator = GENERATORS.get(raw["generator"])
        if generator is None:
            raise ShowError(f"{where}: {key}.generator: unknown generator {raw['generator']!r} (known: {', '.join(GENERATORS)})")
        params = dict(_mapping(where, f"{key}.params", raw.get("params")))
        if "center" in params:
            params["center"] = _vector(where, f"{key}.params.center", params["center"])
        if "spacing_m" not in params:
            raise ShowError(f"{where}: {key}.params.spacing_m: required for a generated formation")
        try:
            points = generator(n, **params)
        except TypeError as exc:
            raise ShowError(f"{where}: {key}.params: {exc}") from None
        colors = np.broadcast_to(color, (n, 3)).copy()
    else:
        path = base_dir / str(raw["file"])
        loaded = formations.load_formation(path)
        if len(loaded) != n:
            raise ShowError(f"{where}: {key}.file: {path} has {len(loaded)} points, the show has {n} drones")
        points = loaded.points
        colors = loaded.colors if loaded.colors is not None else np.broadcast_to(color, (n, 3)).copy()
    return _FormationSpec(name, np.asarray(points, dtype=np.float64), np.asarray(colors, dtype=np.uint8), hold_s)


# ---- planning --------------------------------------------------------------------------------


def _fade(first: np.ndarray, last: np.ndarray, steps: int) -> np.ndarray:
    """(steps, n, 3) uint8 colours fading linearly from ``first`` to ``last`` (n, 3)."""
    w = np.linspace(0.0, 1.0, steps)[:, None, None]
    return np.rint(first[None].astype(np.float64) * (1 - w) + last[None].astype(np.float64) * w).astype(np.uint8)


def plan_show(show_yaml, n_drones: int | None = None, config: PlannerConfig | None = None,
              executor: Executor | None = None) -> ShowPlan:
    """Plan the show described by ``show_yaml``; ``n_drones`` overrides its ``drones:`` (generated formations only).

    ``executor`` plans the independent parts (the transitions and both returns); by default a
    local process pool with one process per core. Any executor gives the same plan.
    """
    path = Path(show_yaml)
    where = str(path)
    raw = _mapping(where, "(top level)", read_yaml(path, ShowError))
    _known(where, "", raw, ("name", "drones", "origin", "takeoff", "formations", "policy", "planner_config"))
    n = n_drones if n_drones is not None else raw.get("drones", 100)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ShowError(f"{where}: drones: must be a positive integer, got {n!r}")
    if config is None:
        config = load_planner_config(path.parent / raw["planner_config"] if "planner_config" in raw else None)
    origin = dict(DEFAULT_ORIGIN)
    origin_raw = _mapping(where, "origin", raw.get("origin"))
    _known(where, "origin.", origin_raw, DEFAULT_ORIGIN)
    for key, value in origin_raw.items():
        origin[key] = _number(where, f"origin.{key}", value, minimum=-math.inf)
    if not (-90 <= origin["lat"] <= 90 and -180 <= origin["lon"] <= 180):
        raise ShowError(f"{where}: origin: lat must be within -90..90 and lon within -180..180")
    takeoff_raw = _mapping(where, "takeoff", raw.get("takeoff"))
    _known(where, "takeoff.", takeoff_raw, ("spacing_m", "altitude_m", "row_interval_s", "color"))
    separation = config.limits.min_separation_m
    spacing = _number(where, "takeoff.spacing_m", takeoff_raw.get("spacing_m", 3.0), minimum=separation)
    altitude = _number(where, "takeoff.altitude_m", takeoff_raw.get("altitude_m", 5.0), minimum=separation)
    row_interval = _number(where, "takeoff.row_interval_s", takeoff_raw.get("row_interval_s", 1.0))
    ground_color = _color(where, "takeoff.color", takeoff_raw.get("color", list(GROUND_COLOR)))
    specs_raw = raw.get("formations")
    if not isinstance(specs_raw, list) or not specs_raw:
        raise ShowError(f"{where}: formations: must be a non-empty list")
    specs = [_formation(where, k, item, n, path.parent) for k, item in enumerate(specs_raw)]
    for k, spec in enumerate(specs):
        formations.check_separation(spec.points, separation, name=f"{where}: formations[{k}] ({spec.name})")
    policy = validate_policy(where, raw.get("policy"))
    name = str(raw.get("name", path.stem))
    return _plan(name, n, config, origin, spacing, altitude, row_interval, ground_color, specs, policy, executor)


def _local_pool() -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=os.cpu_count() or 1)


def _takeoff(ground: np.ndarray, air: np.ndarray, row_interval_s: float, ground_colors: np.ndarray, dt: float, config):
    """("takeoff", positions, colors): rows (along +x) climb one after another from ``ground`` to ``air`` (n, 3)."""
    row = np.unique(np.round(ground[:, 0], 6), return_inverse=True)[1]
    takeoff_steps = np.rint(row * row_interval_s / dt).astype(np.int64)
    climb = straight_moves(ground, air, dt, planning_limits(config), takeoff_steps)
    climb = np.concatenate([climb, climb[-1:]])  # a closing sample at rest, so the show's timeline is unchanged
    return "takeoff", climb, np.broadcast_to(ground_colors, climb.shape).copy()


def _plan(name, n, config, origin, spacing, altitude, row_interval, ground_color, specs, policy, executor) -> ShowPlan:
    dt = float(config.dt_s)
    ground = formations.takeoff_grid(n, spacing)
    segments, transition_figures = _segments(ground, altitude, row_interval, ground_color, specs, dt, config, executor)
    positions, colors, phases = _timeline(segments, dt)
    report = {**_verify_show(positions, dt, ground, config), "transitions": transition_figures}
    return ShowPlan(
        name=name,
        show_id=show_id_of(positions, colors, ground),
        dt=dt,
        positions=positions,
        colors=colors,
        takeoff=ground,
        origin=(origin["lat"], origin["lon"], origin["alt"]),
        heading_deg=origin["heading_deg"],
        phases=phases,
        policy=policy,
        report=report,
    )


def _segments(ground, altitude, row_interval, ground_color, specs, dt, config, executor):
    """[(phase, positions (steps, n, 3), colors (steps, n, 3) uint8)] from takeoff to landed, drone-ordered,
    and each transition's figures (_transition_figures)."""
    n = len(ground)
    air = ground + np.array([0.0, 0.0, altitude])
    ground_colors = np.broadcast_to(ground_color, (n, 3))
    with contextlib.nullcontext(executor) if executor is not None else _local_pool() as pool:
        # the free return to the takeoff grid (for the fallback ending) is independent of the
        # transitions and usually the longest plan of all, so it starts first
        free_home = pool.submit(plan_scheduled, specs[-1].points, air, config)
        starts = [air] + [spec.points for spec in specs[:-1]]
        transitions = [pool.submit(plan_scheduled, s, spec.points, config) for s, spec in zip(starts, specs)]
        segments = [_takeoff(ground, air, row_interval, ground_colors, dt, config)]
        slot = np.arange(n)  # drone k sits on row slot[k] of the current formation
        color = ground_colors.copy()
        transition_figures = []
        for spec, future in zip(specs, transitions):
            plan = future.result()
            transition_figures.append(_transition_figures(spec.name, plan.stats["verify_report"].figures))
            moves = plan.positions[:, slot]
            slot = plan.assignment[slot]
            target_color = spec.colors[slot]
            segments.append((f"transition:{spec.name}", moves, _fade(color, target_color, len(moves))))
            color = target_color
            hold = int(round(spec.hold_s / dt))
            if hold:
                segments.append((f"hold:{spec.name}", np.repeat(moves[-1:], hold + 1, axis=0), np.repeat(color[None], hold + 1, axis=0)))
        staged = pool.submit(staged_return, specs[-1].points, slot, ground, altitude, dt, config)
        layered = layered_return(free_home.result(), slot, air, altitude, dt, config)
        staged = staged.result()
    ending = min((e for e in (staged, layered) if e is not None), key=lambda e: sum(len(pos) - 1 for _, pos in e))
    for phase, pos in ending:
        fade = _fade(color, ground_colors, len(pos)) if phase == "return" else np.broadcast_to(ground_colors, pos.shape).copy()
        segments.append((phase, pos, fade))
    return segments, transition_figures


def _timeline(segments: list[tuple[str, np.ndarray, np.ndarray]], dt: float):
    """(positions, colors, phases) of consecutive (phase, positions, colors) segments, each starting
    where the previous one ended; each segment is released once copied, so the show is held about once."""
    steps = 1 + sum(len(pos) - 1 for _, pos, _ in segments)
    n = segments[0][1].shape[1]
    positions, colors = np.empty((steps, n, 3)), np.empty((steps, n, 3), dtype=np.uint8)
    phases, k, t = [], 0, 0.0
    segments.reverse()
    while segments:
        phase, pos, col = segments.pop()
        skip = 0 if k == 0 else 1  # the first sample repeats the previous segment's last
        positions[k : k + len(pos) - skip], colors[k : k + len(pos) - skip] = pos[skip:], col[skip:]
        k += len(pos) - skip
        duration = (len(pos) - 1) * dt
        phases.append((phase, round(t, 6), round(t + duration, 6)))
        t += duration
    return positions, colors, phases


def show_id_of(positions: np.ndarray, colors: np.ndarray, takeoff: np.ndarray) -> int:
    """The show's id: CRC32 of its trajectories, colours and takeoff spots (as planned, float64 and uint8)."""
    return zlib.crc32(positions.tobytes() + colors.tobytes() + takeoff.tobytes()) & 0xFFFFFFFF


def staged_return(last: np.ndarray, slot: np.ndarray, ground: np.ndarray, altitude_m: float, dt: float, config):
    """[("return", …), ("landing", …)] (steps, n, 3) each, drone-ordered; None if scheduled-lines finds no plan.

    Drone k flies straight from its point ``last[slot[k]]`` to above its own spot ``ground[k]``,
    staged at its formation height less the drop that brings the lowest drone to ``altitude_m``
    (drones one above another stay one above another, so their legs do not cross), then each
    drone descends in its own column as soon as no other drone can cross it (planner.reshuffle.land_when_clear).
    """
    height = last[slot, 2] - last[:, 2].min() + altitude_m
    staging = ground + np.column_stack([np.zeros((len(ground), 2)), height])
    assignment = np.empty(len(slot), dtype=np.int64)
    assignment[slot] = np.arange(len(slot))
    try:
        home = plan_scheduled(last, staging, config, assignment)
    except NoValidPlanError:
        return None
    flight, landing = land_when_clear(home.positions[:, slot], ground, dt, planning_limits(config))
    return [("return", flight), ("landing", landing)]


def layered_return(home, slot: np.ndarray, air: np.ndarray, altitude_m: float, dt: float, config):
    """[("return", …), ("reshuffle", …), ("landing", …)] (steps, n, 3) each, drone-ordered, valid by construction.

    ``home`` is the free-assignment return to ``air``; the reshuffle (planner.reshuffle) then
    brings every drone above its own spot, and the drones land there.
    """
    at_spot = home.assignment[slot]  # drone k hovers above spot at_spot[k]; it must land on spot k
    destination = np.empty(len(slot), dtype=np.int64)
    destination[at_spot] = np.arange(len(slot))
    limits = planning_limits(config)
    layer_spacing_m = limits.min_separation_m + LAYER_MARGIN_M
    shuffle, descent = land_on_spots(air, destination, altitude_m, layer_spacing_m, dt, limits)
    return [("return", home.positions[:, slot]), ("reshuffle", shuffle[:, at_spot]), ("landing", descent[:, at_spot])]


BOUND_FIGURES = ("bottleneck_leg_m", "lower_bound_s", "duration_over_bound", "min_sum_length_m", "path_over_min_sum")
"""planner.verify's figures that compare a plan with the shortest legs between its start and end
formations: they mean something per transition, not for a whole show, which ends where it starts."""
TRANSITION_FIGURES = ("duration_s", "lower_bound_s", "duration_over_bound", "min_separation_m", "path_length_m")
"""The figures report.json keeps per transition (from the transition's own verification)."""


def _verify_show(positions: np.ndarray, dt: float, ground: np.ndarray, config) -> dict:
    """{"ok", "violations", "figures"}: the whole show's verification, without the BOUND_FIGURES."""
    # every drone lands where it took off: the bottleneck leg is 0 m, no need to match ground to ground
    report = verify_plan(positions, dt, ground, ground, config.limits, path_ratio=False, bottleneck_m=0.0)
    if not report.ok:
        raise ShowError(f"show plan fails verification: {'; '.join(report.violations[:3])}")
    figures = {k: v for k, v in report.figures.items() if k not in BOUND_FIGURES}
    return {"ok": bool(report.ok), "violations": list(report.violations), "figures": _plain(figures)}


def _transition_figures(name: str, figures: dict) -> dict:
    """{"name", TRANSITION_FIGURES...} of one transition; no ratio to a bound of 0 s (a formation that does not move)."""
    kept = {k: figures[k] for k in TRANSITION_FIGURES if not (k == "duration_over_bound" and figures["lower_bound_s"] <= 0)}
    return {"name": name, **_plain(kept)}


def _plain(value):
    """JSON-ready copy of nested figures (numpy scalars to Python numbers)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


# ---- SHOWDIR ---------------------------------------------------------------------------------


CSV_CHUNK_DRONES = 50
"""Drones per batch of CSV files that one writer formats (formatting is the cost: about 17 ms per
drone of the 139 s, 1,000-drone demo; batches this size keep two writers busy from 100 drones on)."""


def save_show(directory, show: ShowPlan, writers: Executor | None = None) -> None:
    """Write show.npz, show.json, report.json and drones/drone_NNNN.csv (time_ms,x,y,z,r,g,b) into ``directory``.

    ``writers``: local processes (they write into ``directory``) that format the CSV files in
    batches of CSV_CHUNK_DRONES drones; by default this process formats them all.
    """
    directory = Path(directory)
    (directory / "drones").mkdir(parents=True, exist_ok=True)
    np.savez(directory / "show.npz", positions=show.positions, colors=show.colors, dt=np.float64(show.dt), takeoff=show.takeoff)
    meta = {
        "name": show.name,
        "show_id": show.show_id,
        "origin": {"lat_deg": show.origin[0], "lon_deg": show.origin[1], "alt_m": show.origin[2]},
        "heading_deg": show.heading_deg,
        "phases": [list(p) for p in show.phases],
        "policy": show.policy,
        "drones": int(show.positions.shape[1]),
        "duration_s": round(show.duration_s, 6),
    }
    (directory / "show.json").write_text(json.dumps(meta, indent=2) + "\n")
    (directory / "report.json").write_text(json.dumps(show.report, indent=2) + "\n")
    time_ms = np.rint(np.arange(show.positions.shape[0]) * show.dt * 1000)
    firsts = range(0, show.positions.shape[1], CSV_CHUNK_DRONES)
    batches = [(directory, first, time_ms, show.positions[:, first : first + CSV_CHUNK_DRONES],
                show.colors[:, first : first + CSV_CHUNK_DRONES]) for first in firsts]
    if writers is None:
        for batch in batches:
            _write_drone_csvs(*batch)
    else:
        for written in [writers.submit(_write_drone_csvs, *batch) for batch in batches]:
            written.result()


def _write_drone_csvs(directory: Path, first: int, time_ms: np.ndarray, positions: np.ndarray, colors: np.ndarray) -> None:
    """drones/drone_NNNN.csv of drones first, first + 1, ...: positions and colors (steps, k, 3), time_ms (steps,)."""
    row_format = "%d,%.3f,%.3f,%.3f,%d,%d,%d\n" * len(time_ms)  # one formatting call per drone, not one per row
    for k in range(positions.shape[1]):
        table = np.column_stack([time_ms, positions[:, k], colors[:, k]])
        (directory / "drones" / f"drone_{first + k:04d}.csv").write_text("time_ms,x,y,z,r,g,b\n" + row_format % tuple(table.ravel().tolist()))


def load_show(directory) -> ShowPlan:
    """Read a SHOWDIR written by save_show; ShowError if it is not one, or its arrays do not match its show_id."""
    directory = Path(directory)
    try:
        meta = json.loads((directory / "show.json").read_text())
        with np.load(directory / "show.npz") as arrays:
            positions, colors, takeoff, dt = arrays["positions"], arrays["colors"], arrays["takeoff"], float(arrays["dt"])
        report_path = directory / "report.json"
        report = json.loads(report_path.read_text()) if report_path.is_file() else {}
        origin = meta["origin"]
        show = ShowPlan(
            name=str(meta["name"]),
            show_id=int(meta["show_id"]),
            dt=dt,
            positions=positions,
            colors=colors,
            takeoff=takeoff,
            origin=(float(origin["lat_deg"]), float(origin["lon_deg"]), float(origin["alt_m"])),
            heading_deg=float(meta["heading_deg"]),
            phases=[tuple(p) for p in meta["phases"]],
            policy=meta["policy"],
            report=report,
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ShowError(f"{directory}: not a show directory ({type(exc).__name__}: {exc})") from None
    if show_id_of(positions, colors, takeoff) != show.show_id:
        raise ShowError(f"{directory}: show.npz does not match show.json's show_id {show.show_id:#010x} (edited or damaged)")
    return show
