"""A landing as the drones' files: fitted and encoded at landing time, or planned, verified and encoded
before the flight for every point of the landing grid (planner.landing_grid) and stored in the SHOWDIR.

SHOWDIR/landings/ (written by ``droneshow plan-show``):
- ``index.json``: ``show_id`` (the show's), ``grid_s``, ``dt``, ``samples`` (the grid's show samples, show
  time = sample x dt), ``landing`` (for each, the index of its landing), ``landings`` (each: ``show_id``,
  ``method``, ``duration_s``);
- ``landing_NNNN.npz``: landing NNNN's show file of every slot of the show (``blob`` uint8, the files one
  after another; ``ends`` int64, where each ends), as ``landing_files`` encodes them.
"""

from __future__ import annotations

import json
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleet import showfile
from fleet.landing_bundle import encode_bundle
from planner.config import PlannerConfig, load_planner_config
from planner.errors import InputError
from planner.landing import Landing, plan_landing
from planner.landing_grid import LandingGrid, landing_grid
from planner.show import show_id_of

LANDING_LIGHT = (32, 32, 32)
"""The drones' colour while landing (the takeoff grid's)."""
LANDINGS_DIR = "landings"
REST_TOLERANCE_S = 0.005
"""A show at rest within this much show time of a grid point (15 mm at 3 m/s; the pause instant is a whole
millisecond, float32) flies that point's stored landing."""


def landing_files(landing: Landing, takeoff: np.ndarray, origin, heading_deg: float, slots: np.ndarray) -> tuple[int, list[bytes]]:
    """The landing's show id (from every slot of it: the same for every station) and the show file of each of
    ``slots`` (columns of ``landing``: the trajectory from the formation at rest), in the show frame of
    ``origin`` and ``heading_deg``, fitted all at once (``fleet.showfile.fit_shows``: 500 drones in about a second)."""
    colors = np.broadcast_to(np.array(LANDING_LIGHT, dtype=np.uint8), landing.positions.shape).copy()
    show_id = show_id_of(landing.positions, colors, takeoff)
    trajectories = showfile.fit_shows(landing.positions[:, slots], colors[:, slots], landing.dt, slots.tolist(), show_id,
                                      origin, heading_deg)
    return show_id, [showfile.encode(trajectory) for trajectory in trajectories]


@dataclass(frozen=True)
class StoredLanding:
    """One stored landing: its show id, method, duration and the show file of every slot of the show."""

    show_id: int
    method: str
    duration_s: float
    files: list[bytes]

    def landing(self, dt: float) -> Landing:
        """The landing as its files fly it: positions (steps, n, 3) every ``dt`` s, from the decoded files
        (ShowFileError if one is damaged)."""
        t_s = np.arange(round(self.duration_s / dt) + 1) * dt
        tracks = [showfile.decode(data, f"stored landing {self.show_id:#010x}").position_at(t_s) for data in self.files]
        return Landing(positions=np.stack(tracks, axis=1), dt=dt, method=self.method, figures={})


class StoredLandings:
    """The stored landings of one show (``show_id``) on its ``grid``: held here, or read from ``directory`` when first asked."""

    def __init__(self, show_id: int, grid: LandingGrid, meta: list[dict], grid_s: float,
                 landings: list[StoredLanding] | None = None, directory: Path | None = None) -> None:
        self.show_id, self.grid, self.meta, self.grid_s, self.directory = show_id, grid, meta, grid_s, directory
        self._landings: list[StoredLanding | None] = list(landings) if landings is not None else [None] * len(meta)

    def rest_time_from(self, show_time_s: float) -> float | None:
        """The first grid show time at or after ``show_time_s`` (None: past the last)."""
        times = self.grid.times_s
        i = int(np.searchsorted(times, show_time_s - 1e-9))
        return float(times[i]) if i < len(times) else None

    def at(self, show_time_s: float) -> StoredLanding | None:
        """The stored landing of a show at rest at ``show_time_s``, if that is a grid point (REST_TOLERANCE_S)."""
        times = self.grid.times_s
        i = int(np.argmin(np.abs(times - show_time_s)))
        if abs(times[i] - show_time_s) > REST_TOLERANCE_S:
            return None
        return self.landing_of(int(self.grid.landing[i]))

    def landing_of(self, j: int) -> StoredLanding:
        """Landing ``j`` (of ``meta``), read from the SHOWDIR the first time."""
        if self._landings[j] is None:
            self._landings[j] = _read_landing(self.directory / LANDINGS_DIR / f"landing_{j:04d}.npz", self.meta[j])
        return self._landings[j]

    def bundle(self, slot: int) -> bytes:
        """Show slot ``slot``'s landing bundle (``fleet.landing_bundle``): its file of every stored landing."""
        landings = [self.landing_of(j) for j in range(len(self.meta))]
        return encode_bundle(self.show_id, {landing.show_id: landing.files[slot] for landing in landings})

    def save(self, directory: Path) -> None:
        """Write them into SHOWDIR ``directory`` (landings/, the module docstring)."""
        folder = Path(directory) / LANDINGS_DIR
        folder.mkdir(parents=True, exist_ok=True)
        for j in range(len(self.meta)):
            landing = self.landing_of(j)
            ends = np.cumsum([len(data) for data in landing.files], dtype=np.int64)
            np.savez(folder / f"landing_{j:04d}.npz", blob=np.frombuffer(b"".join(landing.files), dtype=np.uint8), ends=ends)
        index = {"show_id": self.show_id, "grid_s": self.grid_s, "dt": self.grid.dt, "samples": self.grid.samples.tolist(),
                 "landing": self.grid.landing.tolist(), "landings": self.meta}
        (folder / "index.json").write_text(json.dumps(index) + "\n")

    @classmethod
    def load(cls, directory: Path, show_id: int) -> StoredLandings | None:
        """The stored landings of SHOWDIR ``directory`` (None: it has none); InputError in one line if they are
        not of the show ``show_id`` (planned before the show was), or unreadable."""
        path = Path(directory) / LANDINGS_DIR / "index.json"
        if not path.is_file():
            return None
        try:
            index = json.loads(path.read_text())
            samples = np.array(index["samples"], dtype=np.int64)
            landing = np.array(index["landing"], dtype=np.int64)
            meta = [{"show_id": int(m["show_id"]), "method": str(m["method"]), "duration_s": float(m["duration_s"])}
                    for m in index["landings"]]
            formations = np.array([samples[int(np.argmax(landing == j))] for j in range(len(meta))], dtype=np.int64)
            grid = LandingGrid(samples, landing, formations, float(index["dt"]))
            stored_show_id, grid_s = int(index["show_id"]), float(index["grid_s"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: not a landings index ({type(exc).__name__}: {exc})") from None
        if stored_show_id != show_id:
            raise InputError(f"{path}: landings of show {stored_show_id:#010x}, not of this show {show_id:#010x}: plan-show again")
        if len(samples) != len(landing) or (landing.size and not 0 <= landing.min() <= landing.max() < len(meta)):
            raise InputError(f"{path}: samples and landing do not match the {len(meta)} landings")
        return cls(show_id, grid, meta, grid_s, directory=Path(directory))


def _read_landing(path: Path, meta: dict) -> StoredLanding:
    try:
        with np.load(path) as arrays:
            blob, ends = arrays["blob"].tobytes(), arrays["ends"].tolist()
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: unreadable stored landing ({type(exc).__name__}: {exc})") from None
    files = [blob[a:b] for a, b in zip([0, *ends[:-1]], ends)]
    return StoredLanding(meta["show_id"], meta["method"], meta["duration_s"], files)


def plan_stored_landings(plan, grid_s: float, executor: Executor, config: PlannerConfig | None = None,
                         within: list[tuple[float, float]] | None = None) -> StoredLandings:
    """Plan, verify and encode the landing from every distinct formation of ``plan``'s landing grid
    (a planner.show.ShowPlan; ``grid_s`` apart, ``within`` those show-time windows if given), one task per
    formation on ``executor``. LandingError if one cannot be planned."""
    config = config or load_planner_config(None)
    grid = landing_grid(plan.positions, plan.dt, grid_s, within)
    futures = [executor.submit(_stored_landing, plan.positions[k], plan.takeoff, plan.dt, plan.origin, plan.heading_deg, config)
               for k in grid.formations.tolist()]
    landings = [future.result() for future in futures]
    meta = [{"show_id": s.show_id, "method": s.method, "duration_s": s.duration_s} for s in landings]
    return StoredLandings(plan.show_id, grid, meta, grid_s, landings=landings)


def _stored_landing(formation: np.ndarray, takeoff: np.ndarray, dt: float, origin, heading_deg: float,
                    config: PlannerConfig) -> StoredLanding:
    """The verified landing from ``formation`` (n, 3) onto ``takeoff``, encoded for every slot (a worker's task)."""
    landing = plan_landing(formation, takeoff, dt, config)
    show_id, files = landing_files(landing, takeoff, origin, heading_deg, np.arange(len(formation)))
    return StoredLanding(show_id, landing.method, round(landing.duration_s, 6), files)
