"""planner.landing: from the formation at rest at any show time of the demo, every drone lands on its own
spot on a path that the verifier passes (limits, continuous separation, at rest at the end)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from config import config_path
from planner.config import load_planner_config
from planner.errors import InputError
from planner.landing import formation_at, plan_landing
from planner.show import plan_show
from planner.verify import ARRIVAL_TOLERANCE_M, verify_plan

CONFIG = load_planner_config(None)


@pytest.fixture(scope="module", params=[20, 100])
def demo(request):
    return plan_show(config_path("shows", "demo.yaml"), n_drones=request.param)


def assert_lands_each_on_its_own_spot(landing, formation, ground):
    report = verify_plan(landing.positions, landing.dt, formation, ground, CONFIG.limits, path_ratio=False)
    assert report.ok, report.violations
    off_spot_m = np.linalg.norm(landing.positions[-1] - ground, axis=1)
    assert off_spot_m.max() <= ARRIVAL_TOLERANCE_M  # its own spot: n distinct, free spots
    assert np.abs(landing.positions[0] - formation).max() == 0.0  # it starts where the drones rest


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(0.0, 1.0))
def test_from_any_show_time_every_drone_lands_on_its_own_spot_on_a_verified_path(demo, fraction):
    show_time_s = fraction * demo.duration_s
    formation = formation_at(demo.positions, demo.dt, show_time_s)
    landing = plan_landing(formation, demo.takeoff, demo.dt, CONFIG)
    assert_lands_each_on_its_own_spot(landing, formation, demo.takeoff)


@pytest.mark.parametrize("phase", ["takeoff", "transition:sphere", "hold:helix", "transition:cube", "return", "landing"])
def test_each_phase_of_the_show_lands_verified(demo, phase):
    start_s, end_s = next((a, b) for name, a, b in demo.phases if name == phase)
    formation = formation_at(demo.positions, demo.dt, (start_s + end_s) / 2)
    landing = plan_landing(formation, demo.takeoff, demo.dt, CONFIG)
    assert_lands_each_on_its_own_spot(landing, formation, demo.takeoff)
    if phase == "takeoff":  # every drone climbs above its own spot: it just descends again
        assert landing.method == "vertical"
        assert np.abs(landing.positions[:, :, :2] - demo.takeoff[None, :, :2]).max() < 1e-9


def test_drones_on_the_ground_stay_there_while_the_others_land(demo):
    show_time_s = next(a + 2.0 for name, a, _ in demo.phases if name == "hold:sphere")
    formation = formation_at(demo.positions, demo.dt, show_time_s)
    down = np.arange(0, len(formation), 7)
    formation[down] = demo.takeoff[down]  # e.g. excluded before the start
    landing = plan_landing(formation, demo.takeoff, demo.dt, CONFIG)
    assert_lands_each_on_its_own_spot(landing, formation, demo.takeoff)
    assert np.all(landing.positions[:, down] == demo.takeoff[down])


def test_formation_at_interpolates_between_samples():
    positions = np.zeros((3, 1, 3))
    positions[:, 0, 0] = [0.0, 1.0, 3.0]
    assert formation_at(positions, 0.5, 0.75)[0, 0] == pytest.approx(2.0)
    assert formation_at(positions, 0.5, 9.0)[0, 0] == 3.0  # after the end: the last sample
    assert formation_at(positions, 0.5, -1.0)[0, 0] == 0.0


def test_a_formation_that_does_not_match_the_ground_spots_is_refused():
    with pytest.raises(InputError, match="formation"):
        plan_landing(np.zeros((3, 3)), np.zeros((4, 3)), 0.04, CONFIG)


LANDING_DIGEST = """
import hashlib, sys
from config import config_path
from planner.config import load_planner_config
from planner.landing import formation_at, plan_landing
from planner.show import plan_show
plan = plan_show(config_path("shows", "demo.yaml"), n_drones=20)
tau = float(sys.argv[1])
landing = plan_landing(formation_at(plan.positions, plan.dt, tau), plan.takeoff, plan.dt, load_planner_config(None))
print(landing.method, hashlib.sha256(landing.positions.tobytes()).hexdigest())
"""


@pytest.mark.parametrize("show_time_s", [9.0, 21.5])  # mid-transition to the sphere, the helix hold
def test_every_station_plans_the_same_landing_from_the_same_formation(show_time_s):
    """Several stations each plan the whole show's landing and fly their share of it: the tracks must be the
    same to the bit in every process (here with different hash seeds, as separate station processes have)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).parents[2]
    outputs = {subprocess.run([sys.executable, "-c", LANDING_DIGEST, str(show_time_s)], cwd=repo, check=True, text=True,
                              capture_output=True, timeout=120,
                              env={**os.environ, "PYTHONHASHSEED": seed, "PYTHONPATH": str(repo)}).stdout
               for seed in ("1", "2")}
    assert len(outputs) == 1, outputs
