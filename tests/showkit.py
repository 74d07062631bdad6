"""A tiny synthetic show for workflow tests (staggered takeoff, hover, landing, on a 3 m grid), and a
station flying it: a link, a simulated fleet on its takeoff spots, RTK forwarding and the workflow."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from types import SimpleNamespace

import numpy as np

from fleet import gpstime
from fleet.mavlink.link import MavlinkLink
from gcs.assets import assets_from_plan
from gcs.commands import CommandClient
from gcs.operation import show_frame_of
from gcs.params import ParamClient
from gcs.retry import Backoff
from gcs.rtk import RtkForwarder, file_source
from gcs.workflow import ShowAssets, ShowWorkflow, WorkflowOptions
from planner.show import show_id_of
from sitl.faults import faults_from_dict, load_faults
from sitl.fleet import DEFAULT_ORIGIN, SimFleet, grid_takeoff
from testkit import REPO

FAULTS_DIR = REPO / "config" / "faults"
CAPTURE = REPO / "tests" / "data" / "rtcm" / "pygpsdata-RTCM3.log"

DT = 0.04
STAGGER_S = 0.1  # between consecutive drones' takeoffs, ...
STAGGER_SPAN_S = 2.0  # ... but all of them take off within this, so that every drone is up before the descent
CLIMB_S = 3.0
HOVER_UNTIL_S = 7.0
ALTITUDE_M = 3.0


def _smooth_step(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def small_plan(n: int, policy: dict | None = None):
    """A ShowPlan-shaped object: each drone climbs ALTITUDE_M, hovers, and lands where it took off.

    Takeoffs are staggered by STAGGER_S, squeezed into STAGGER_SPAN_S for large fleets (with 0.1 s
    at 100 drones the last third would start climbing after the descent began, and never fly).
    """
    takeoff = grid_takeoff(n, 3.0)
    t = np.arange(0.0, HOVER_UNTIL_S + CLIMB_S + 0.5, DT)
    start_s = 0.5 + min(STAGGER_S, STAGGER_SPAN_S / max(n, 1)) * np.arange(n)
    up = _smooth_step((t[:, None] - start_s[None, :]) / CLIMB_S)
    down = _smooth_step((t[:, None] - HOVER_UNTIL_S) / CLIMB_S)
    positions = np.repeat(takeoff[None, :, :], t.size, axis=0)
    positions[:, :, 2] = ALTITUDE_M * (up - down)
    positions[:, :, 2] = np.maximum(positions[:, :, 2], 0.0)
    colors = np.full((t.size, n, 3), 255, dtype=np.uint8)
    return SimpleNamespace(
        name="test-hover",
        show_id=show_id_of(positions, colors, takeoff),
        dt=DT,
        positions=positions,
        colors=colors,
        takeoff=takeoff,
        origin=DEFAULT_ORIGIN,
        heading_deg=0.0,
        phases=[("takeoff", 0.0, CLIMB_S), ("show", CLIMB_S, HOVER_UNTIL_S), ("landing", HOVER_UNTIL_S, float(t[-1]))],
        policy={"countdown_s": 4, "abort": "land", "allow_exclude": True, **(policy or {})},
    )


def ring_show_yaml(name: str, drones: int, hold_s: float = 1.0, allow_exclude: bool = False,
                   rtk_loss: str = "continue") -> str:
    """A show YAML for planner.show: ``drones`` take off from a 3 m grid to one ring at 6 m, hold, and land."""
    return f"""\
name: {name}
drones: {drones}
origin: {{lat: 47.397742, lon: 8.545594, alt: 488.0, heading_deg: 0.0}}
takeoff: {{spacing_m: 3.0, altitude_m: 3.0, row_interval_s: 0.2, color: [32, 32, 32]}}
formations:
  - {{name: ring, generator: ring, params: {{spacing_m: 3.0, center: [0, 0, 6]}}, hold_s: {hold_s:g}, color: [255, 40, 40]}}
policy: {{abort: land, allow_exclude: {str(allow_exclude).lower()}, rtk_required: false, countdown_s: 5, rtk_loss: {rtk_loss}}}
"""


def small_assets(n: int, policy: dict | None = None) -> tuple[object, ShowAssets]:
    plan = small_plan(n, policy)
    return plan, assets_from_plan(plan)


@contextlib.asynccontextmanager
async def station(
    n: int,
    policy: dict | None = None,
    faults: dict | str | None = None,
    key: bytes | None = None,
    rtk: bool = True,
    takeoff_shift: dict | None = None,
    stream_rates_hz: dict[int, float] | None = None,
):
    """A link (signed with ``key`` when given), ``n`` simulated drones on the show's takeoff spots
    (holding ``key``, suffering ``faults``: a dict or a config/faults file name; slot → (dx, dy) m in
    ``takeoff_shift`` moves a drone off its spot; telemetry rates by message id in ``stream_rates_hz``),
    and RTK forwarding (unless ``rtk`` is False: then start :func:`forwarding_rtk` yourself)."""
    _, assets = small_assets(n, policy)
    takeoff = assets.takeoff.copy()
    for slot, shift in (takeoff_shift or {}).items():
        takeoff[slot, :2] += shift
    if isinstance(faults, str):
        fault_plan = load_faults(FAULTS_DIR / faults)
    else:
        fault_plan = faults_from_dict(faults) if faults else None
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=key) as link:
        async with SimFleet(
            n, gcs=link.local_address, takeoff=takeoff, origin=assets.origin, faults=fault_plan, signing_key=key,
            stream_rates_hz=stream_rates_hz,
        ) as sim:
            if not rtk:
                yield link, sim, assets
                return
            async with forwarding_rtk(link):
                yield link, sim, assets


@contextlib.asynccontextmanager
async def forwarding_rtk(link: MavlinkLink):
    """The bundled RTCM3 capture forwarded to the fleet over ``link`` while the block runs."""
    rtk = asyncio.create_task(RtkForwarder(link, file_source(CAPTURE, period_s=0.5)).run())
    try:
        yield
    finally:
        rtk.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await rtk


def workflow(link, assets, n, operator=None, retries: int | None = None, **options) -> ShowWorkflow:
    """The station's workflow for ``n`` drones; ``retries`` overrides its command and parameter retry budget."""
    flow = ShowWorkflow(
        link, assets, WorkflowOptions(expected_drones=n, **options), show_frame_of(assets), gpstime.unix_to_gps, operator
    )
    if retries is not None:
        backoff = dataclasses.replace(Backoff(), max_retries=retries)
        flow.commands, flow.params = CommandClient(link, backoff), ParamClient(link, backoff)
    return flow
