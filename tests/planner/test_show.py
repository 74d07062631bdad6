"""plan-show: YAML validation naming the key, and the whole-show timeline written to a SHOWDIR."""

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import yaml

from config import config_path
from planner.errors import InputError
from planner.show import load_show, plan_show, save_show
from testkit import run_droneshow

DEMO = config_path("shows", "demo.yaml")


def write_show(tmp_path: Path, **changes) -> Path:
    show = yaml.safe_load(DEMO.read_text())
    for dotted, value in changes.items():
        keys = dotted.split("__")
        node = show
        for key in keys[:-1]:
            node = node[int(key)] if isinstance(node, list) else node[key]
        last = int(keys[-1]) if isinstance(node, list) else keys[-1]
        node[last] = value
    path = tmp_path / "show.yaml"
    path.write_text(yaml.safe_dump(show))
    return path


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"policy__abort": "explode"}, "policy.abort"),
        ({"policy__rtk_loss": "panic"}, "policy.rtk_loss"),
        ({"policy__allow_exclude": "maybe"}, "policy.allow_exclude"),
        ({"policy__countdown_s": -3}, "policy.countdown_s"),
        ({"policy__fuel": 1}, "policy.fuel"),
        ({"drones": 0}, "drones"),
        ({"colour": 1}, "colour"),
        ({"origin__lat": 123.0}, "origin"),
        ({"takeoff__spacing_m": 1.0}, "takeoff.spacing_m"),
        ({"formations": []}, "formations"),
        ({"formations__0__generator": "pyramid"}, r"formations\[0\].generator"),
        ({"formations__1__color": [300, 0, 0]}, r"formations\[1\].color"),
        ({"formations__1__params": {"center": [0, 0, 25]}}, r"formations\[1\].params.spacing_m"),
        ({"formations__2__hold_s": "long"}, r"formations\[2\].hold_s"),
        ({"formations__0__params": {"spacing_m": 1.0, "center": [0, 0, 25]}}, r"formations\[0\]"),
    ],
)
def test_bad_show_yaml_names_the_key(tmp_path, changes, key):
    path = write_show(tmp_path, **changes)
    with pytest.raises(InputError, match=key) as error:
        plan_show(path, n_drones=None if "drones" in changes else 12)
    assert "\n" not in str(error.value) and str(path) in str(error.value)


def test_file_formation_of_the_wrong_size_names_the_key(tmp_path):
    (tmp_path / "five.csv").write_text("x,y,z\n" + "".join(f"{3 * k},0,20\n" for k in range(5)))
    path = write_show(tmp_path, formations__0={"file": "five.csv", "hold_s": 1})
    with pytest.raises(InputError, match=r"formations\[0\].file: .*5 points, the show has 12 drones"):
        plan_show(path, n_drones=12)


def test_cli_reports_bad_yaml_in_one_line_with_exit_code_2(tmp_path):
    path = write_show(tmp_path, policy__abort="explode")
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "plan-show", str(path), "-o", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "policy.abort" in result.stderr and "Traceback" not in result.stderr


@pytest.fixture(scope="module")
def small_show():
    return plan_show(DEMO, n_drones=16)


def test_show_takes_off_and_lands_each_drone_on_its_own_spot(small_show):
    show = small_show
    np.testing.assert_array_equal(show.positions[0], show.takeoff)
    np.testing.assert_allclose(show.positions[-1], show.takeoff, atol=1e-9)
    assert np.all(show.takeoff[:, 2] == 0.0)
    names = [p[0] for p in show.phases]
    assert names[0] == "takeoff" and names[-1] == "landing"
    for (_, _, end), (_, begin, _) in zip(show.phases, show.phases[1:]):
        assert begin == pytest.approx(end)  # phases tile the show
    assert show.phases[-1][2] == pytest.approx(show.duration_s)
    assert show.report["ok"] and show.report["violations"] == []


def test_rows_take_off_one_after_another(small_show):
    show = small_show
    first_moving = np.argmax(show.positions[:, :, 2] > 1e-9, axis=0)
    x = show.takeoff[:, 0]
    rows = np.unique(x)
    starts = [first_moving[x == row].min() for row in rows]
    assert np.all(np.diff(starts) > 0)


def test_drones_show_their_formation_colour_during_holds(small_show, tmp_path):
    show = small_show
    demo = yaml.safe_load(DEMO.read_text())
    for spec in demo["formations"]:
        _, t0, t1 = next(p for p in show.phases if p[0] == f"hold:{spec['name']}")
        k = int(round((t0 + t1) / 2 / show.dt))
        assert np.all(show.colors[k] == np.array(spec["color"], dtype=np.uint8))


def test_showdir_round_trip_and_csv_layout(small_show, tmp_path):
    save_show(tmp_path, small_show)
    loaded = load_show(tmp_path)
    np.testing.assert_array_equal(loaded.positions, small_show.positions)
    np.testing.assert_array_equal(loaded.colors, small_show.colors)
    assert loaded.show_id == small_show.show_id and 0 <= loaded.show_id < 2**32
    meta = json.loads((tmp_path / "show.json").read_text())
    assert meta["drones"] == 16 and meta["duration_s"] == pytest.approx(small_show.duration_s)
    assert set(meta["policy"]) == {"abort", "allow_exclude", "rtk_required", "countdown_s", "rtk_loss"}
    lines = (tmp_path / "drones" / "drone_0003.csv").read_text().splitlines()
    assert lines[0] == "time_ms,x,y,z,r,g,b"
    assert len(lines) - 1 == small_show.positions.shape[0]
    t, x, y, z, r, g, b = lines[-1].split(",")
    assert int(t) == round(small_show.duration_s * 1000)
    assert float(x) == pytest.approx(small_show.takeoff[3, 0], abs=1e-3)
    assert json.loads((tmp_path / "report.json").read_text())["ok"] is True


def test_show_is_deterministic(small_show):
    again = plan_show(DEMO, n_drones=16)
    assert again.positions.tobytes() == small_show.positions.tobytes()
    assert again.show_id == small_show.show_id


def _phase_steps(show, name):
    _, t0, t1 = next(p for p in show.phases if p[0] == name)
    return int(round(t0 / show.dt)), int(round(t1 / show.dt))


def test_staged_return_flies_straight_above_the_own_spots_keeping_the_height_order(small_show):
    show = small_show
    assert "reshuffle" not in [p[0] for p in show.phases]  # the 16-drone demo needs no reshuffle
    first, last = _phase_steps(show, "return")
    np.testing.assert_allclose(show.positions[last, :, :2], show.takeoff[:, :2], atol=1e-9)
    flight = show.positions[first : last + 1]
    above_spot = np.all(np.abs(flight[:, :, :2] - show.takeoff[None, :, :2]) < 1e-9, axis=2)
    arrival = np.argmax(above_spot, axis=0)  # from here on each drone only descends
    assert np.all(above_spot[arrival.max() :])
    before, after = flight[0, :, 2], flight[arrival, np.arange(flight.shape[1]), 2]
    assert np.array_equal(np.sign(before[:, None] - before[None]), np.sign(np.round(after[:, None] - after[None], 9)))
    landing = show.positions[last:]
    assert np.all(np.abs(landing[:, :, :2] - show.takeoff[None, :, :2]) < 1e-9)  # straight down in the own column


def test_without_a_staged_return_the_layered_reshuffle_still_lands_each_drone_on_its_spot(small_show, monkeypatch):
    import planner.show as show_module

    monkeypatch.setattr(show_module, "staged_return", lambda *args: None)
    with ThreadPoolExecutor(max_workers=2) as threads:  # threads see the patched module; a process pool would not
        layered = plan_show(DEMO, n_drones=16, executor=threads)
    assert [p[0] for p in layered.phases][-3:] == ["return", "reshuffle", "landing"]
    np.testing.assert_allclose(layered.positions[-1], layered.takeoff, atol=1e-9)
    assert layered.report["ok"] and layered.report["violations"] == []
    assert small_show.duration_s < layered.duration_s  # the shorter ending is chosen


def test_report_keeps_bound_figures_per_transition_and_only_whole_show_figures_for_the_show(small_show):
    report = json.loads(json.dumps(small_show.report, allow_nan=False))  # strict JSON: no inf, no nan
    assert not {"duration_over_bound", "lower_bound_s", "min_sum_length_m", "path_over_min_sum"} & set(report["figures"])
    assert report["figures"]["duration_s"] == pytest.approx(small_show.duration_s)
    demo = yaml.safe_load(DEMO.read_text())
    assert [t["name"] for t in report["transitions"]] == [spec["name"] for spec in demo["formations"]]
    for transition in report["transitions"]:
        first, last = _phase_steps(small_show, f"transition:{transition['name']}")
        assert transition["duration_s"] == pytest.approx((last - first) * small_show.dt)
        assert 1.0 <= transition["duration_over_bound"] <= 1.15
        assert transition["duration_s"] == pytest.approx(transition["duration_over_bound"] * transition["lower_bound_s"])


def test_cli_prints_no_meaningless_figures_and_a_line_per_transition(tmp_path):
    demo = yaml.safe_load(DEMO.read_text())
    path = write_show(tmp_path, formations__1=demo["formations"][0] | {"name": "sphere again"})  # a transition that does not move
    result = run_droneshow("plan-show", str(path), "-o", str(tmp_path / "out"), "--drones", "12", timeout_s=120)
    assert result.returncode == 0, result.stderr
    assert "inf" not in result.stdout.replace("info", "") and "nan" not in result.stdout
    (show_line,) = [line for line in result.stdout.splitlines() if line.strip().startswith("whole show:")]
    assert "duration_over_bound" not in show_line and "min_sum_length_m" not in show_line and "max_jerk_mps3" in show_line
    transitions = [line.strip() for line in result.stdout.splitlines() if line.strip().startswith("transition ")]
    assert [line.split(":")[0] for line in transitions] == ["transition sphere", "transition sphere again", "transition cube"]
    assert "duration_over_bound" in transitions[0] and "duration_over_bound" not in transitions[1]
