"""What the workflow flies, built from a planned show: the plan per slot and each slot's show file."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from fleet import showfile
from gcs.landing_files import StoredLandings
from gcs.policy import ShowPolicy
from gcs.workflow import ShowAssets
from planner.errors import InputError
from planner.show import ShowPlan


@dataclass
class PlannedShow(ShowPlan):
    """A ShowPlan with the landings planned for it before the flight (gcs.landing_files; None: none)."""

    landings: StoredLandings | None = None


def show_plan_from(path: Path, generate: int | None = None):
    """The ``planner.show.ShowPlan`` that ``path`` names: a show YAML, planned now (for ``generate`` drones
    if given), or a SHOWDIR planned before by ``droneshow plan-show``, read back in well under a second
    (a :class:`PlannedShow`, with the landings stored there)."""
    from planner.show import load_show, plan_show

    if Path(path).is_dir():
        if generate is not None:
            raise InputError(f"{path}: a planned show directory has its drones already; --generate/--drones re-plan a show YAML")
        plan = load_show(path)
        return with_landings(plan, StoredLandings.load(path, plan.show_id))
    return plan_show(path, generate)


def with_landings(plan: ShowPlan, landings: StoredLandings | None) -> PlannedShow:
    """``plan`` carrying ``landings``."""
    fields = {f.name: getattr(plan, f.name) for f in dataclasses.fields(ShowPlan)}
    return PlannedShow(**fields, landings=landings)


def assets_from_plan(plan, firmware: str = "droneshow") -> ShowAssets:
    """Encode one show file per slot of ``plan`` (a ``planner.show.ShowPlan``, or a :class:`PlannedShow` whose
    stored landings the assets keep) and validate its policy; for ``firmware="skybrush"`` the files are
    Skybrush's ``.skyb`` (``fleet.skybrush.convert``), and no landing is stored."""
    policy = ShowPolicy.from_dict(plan.policy, f"show {plan.name!r}")
    files = [
        showfile.encode(
            showfile.fit_show(
                plan.positions[:, slot], plan.colors[:, slot], plan.dt, slot, plan.show_id, plan.origin, plan.heading_deg
            )
        )
        for slot in range(plan.positions.shape[1])
    ] if firmware == "droneshow" else _skyb_files(plan)
    return ShowAssets(
        name=plan.name,
        positions=plan.positions,
        dt=float(plan.dt),
        takeoff=plan.takeoff,
        origin=tuple(plan.origin),
        heading_deg=float(plan.heading_deg),
        policy=policy,
        files=files,
        landings=getattr(plan, "landings", None) if firmware == "droneshow" else None,
    )


def _skyb_files(plan) -> list[bytes]:
    from fleet.skybrush.convert import drone_skyb

    try:
        return [drone_skyb(plan.positions[:, slot], plan.colors[:, slot], plan.dt) for slot in range(plan.positions.shape[1])]
    except ValueError as exc:  # the show does not fit the format (range, segment length)
        raise InputError(f"{plan.name}: cannot be written as .skyb for the Skybrush firmware: {exc}") from None
