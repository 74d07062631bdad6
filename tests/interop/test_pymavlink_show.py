"""A plain pymavlink script uploads the demo show to every one of its 100 drones, and the fleet flies it as planned.

CI flies the first ``CI_FLIGHT_S`` seconds (takeoff and the start of the first transition); the
whole show, to every drone landed, is ``-m slow``. The tracking error bound is stated in
docs/protocol.md ("Interoperability: a plain pymavlink ground script").
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import numpy as np
import pytest

from fleet import gpstime, showfile
from fleet.stage import ShowStage
from planner.show import plan_show
from sitl.fleet import SimFleet

CLIENT = Path(__file__).with_name("pymavlink_show_client.py")
DEMO = Path(__file__).resolve().parents[2] / "config" / "shows" / "demo.yaml"
TRACKING_TOLERANCE_M = 0.25  # recorded truth vs the planned 25 Hz samples, every drone, every sample
CI_FLIGHT_S = 12.0
MAX_RECORD_GAP_S = 0.5
START_IN_S = 4.0
CLIENT_TIMEOUT_S = 120.0


@pytest.fixture(scope="module")
def demo():
    """The embedded demo show (100 drones) and one show file per drone."""
    plan = plan_show(DEMO)
    files = [
        showfile.encode(showfile.fit_show(plan.positions[:, k], plan.colors[:, k], plan.dt, k, plan.show_id, plan.origin, plan.heading_deg))
        for k in range(plan.positions.shape[1])
    ]
    return plan, files


async def upload_and_arm(fleet, plan, files, tmp_path) -> tuple[float, float]:
    """Run the pymavlink client against every drone; returns (upload wall time s, GPS start time s)."""
    args = []
    for k, (data, (_, port)) in enumerate(zip(files, fleet.endpoints)):
        path = tmp_path / f"drone_{k:03d}.bin"
        path.write_bytes(data)
        args.append(f"{port}={path}")
    lat, lon, alt = plan.origin
    process = await asyncio.create_subprocess_exec(
        sys.executable, str(CLIENT), "--start-in", str(START_IN_S), "--origin", f"{lat},{lon},{alt}",
        "--heading", str(plan.heading_deg), *args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        out, err = await asyncio.wait_for(process.communicate(), CLIENT_TIMEOUT_S)
    finally:
        if process.returncode is None:
            process.kill()
    assert process.returncode == 0, err.decode()[-2000:]
    fields = dict(line.split("=", 1) for line in out.decode().split())
    return float(fields["upload_s"]), float(fields["start_gps_s"])


def tracking_error_m(fleet, plan, start_gps_s: float, until_s: float) -> np.ndarray:
    """Per drone, the largest distance (m) between the recorded truth and the plan over show time 0..until_s.

    The record must cover the window: no gap over ``MAX_RECORD_GAP_S`` (a starved simulator
    records less often than 25 Hz, never slower than real time).
    """
    record = fleet.recorder.arrays()
    t = record["gps_time_s"] - start_gps_s
    inside = (t >= 0.0) & (t <= until_s)
    covered = np.concatenate([[0.0], t[inside], [until_s]])
    assert np.diff(covered).max() < MAX_RECORD_GAP_S, f"the truth record has a gap of {np.diff(covered).max():.2f} s"
    planned_t = np.arange(plan.positions.shape[0]) * plan.dt
    planned = np.stack([
        np.stack([np.interp(t[inside], planned_t, plan.positions[:, k, i]) for i in range(3)], axis=1)
        for k in range(plan.positions.shape[1])
    ], axis=1)  # fmt: skip
    return np.linalg.norm(record["positions"][inside] - planned, axis=2).max(axis=0)


def demo_fleet(plan) -> SimFleet:
    return SimFleet(plan.positions.shape[1], gcs=("127.0.0.1", 9), takeoff=plan.takeoff, origin=plan.origin, heading_deg=plan.heading_deg)


async def test_pymavlink_uploads_the_demo_to_all_100_drones_and_the_truth_follows_the_plan(demo, tmp_path):
    plan, files = demo
    async with demo_fleet(plan) as fleet:
        _, start = await upload_and_arm(fleet, plan, files, tmp_path)
        assert all(v.stage == ShowStage.WAITING for v in fleet.vehicles)
        await fleet.wait_until(lambda f: gpstime.gps_now() > start + CI_FLIGHT_S, START_IN_S + CI_FLIGHT_S + 10)
    error_m = tracking_error_m(fleet, plan, start, CI_FLIGHT_S)
    assert error_m.max() < TRACKING_TOLERANCE_M, f"drone {error_m.argmax()}: {error_m.max():.3f} m"
    climbed = fleet.recorder.arrays()["positions"][-1, :, 2] - plan.takeoff[:, 2]
    assert climbed.min() > 3.0  # every drone really took off


@pytest.mark.slow
async def test_the_whole_demo_flies_from_a_pymavlink_upload_and_every_drone_lands_on_plan(demo, tmp_path):
    plan, files = demo
    duration_s = (plan.positions.shape[0] - 1) * plan.dt
    async with demo_fleet(plan) as fleet:
        _, start = await upload_and_arm(fleet, plan, files, tmp_path)
        await fleet.wait_until(lambda f: all(v.stage == ShowStage.LANDED for v in f.vehicles), START_IN_S + duration_s + 30)
    error_m = tracking_error_m(fleet, plan, start, duration_s)
    assert error_m.max() < TRACKING_TOLERANCE_M, f"drone {error_m.argmax()}: {error_m.max():.3f} m"
