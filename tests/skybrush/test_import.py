"""``droneshow import``: libskybrush's own fixtures import as libskybrush plays them, verify and preview;
damaged files are refused in one line that names the file and the fault, with exit 2."""

from __future__ import annotations

import base64
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from skybrushkit import libskybrush_source
from skybrushkit import droneshow, sample_with_libskybrush

SOURCE = libskybrush_source()
FIXTURES = SOURCE / "test" / "fixtures" if SOURCE else Path("missing")
INVALID = {"forward_left_back_truncated.skyb": "truncated", "forward_left_back_v2_invalid_chksum.skyb": "CRC32 mismatch"}
VALID = sorted(p.name for p in FIXTURES.glob("*.skyb") if p.name not in INVALID)
needs_fixtures = pytest.mark.skipif(not VALID, reason=f"libskybrush's fixtures not found at {FIXTURES}")


def skybrush_frame(positions: np.ndarray) -> np.ndarray:
    return np.stack([positions[..., 1], -positions[..., 0], positions[..., 2]], axis=-1)


def load(showdir: Path):
    from planner.show import load_show

    return load_show(showdir)


@needs_fixtures
@pytest.mark.parametrize("name", VALID)
def test_each_valid_fixture_imports_as_libskybrush_plays_it(name, tmp_path, libskybrush_sampler):
    run = droneshow("import", str(FIXTURES / name), "--origin", "47.397742,8.545594,488", "-o", str(tmp_path / "show"))
    assert run.returncode == 0, run.stderr
    show = load(tmp_path / "show")
    peer, colors, has_lights = sample_with_libskybrush(libskybrush_sampler, [FIXTURES / name], show.dt, show.positions.shape[0])
    assert np.abs(skybrush_frame(show.positions) - peer).max() <= 0.001
    if has_lights[0]:
        assert np.abs(show.colors.astype(np.int64) - colors).max() <= 1
    else:
        assert (show.colors == 0).all()  # no light program: dark


@needs_fixtures
def test_the_600_s_real_show_verifies_with_every_breach_listed_and_previews(tmp_path):
    run = droneshow("import", str(FIXTURES / "real_show.skyb"), "--origin", "47.397742,8.545594,488", "-o", str(tmp_path / "show"))
    assert run.returncode == 0, run.stderr
    assert load(tmp_path / "show").duration_s == pytest.approx(600.88, abs=0.05)
    verify = droneshow("verify", str(tmp_path / "show"), "--json")
    assert verify.returncode == 1  # a Skybrush show flies faster than droneshow's default limits
    report = json.loads(verify.stdout)
    assert {b["limit"] for b in report["breaches"]} >= {"speed", "accel"}
    assert all(b["drones"] == [0] and 0 <= b["start_s"] <= b["worst_s"] <= b["end_s"] <= 601 for b in report["breaches"])
    assert max(b["worst"] for b in report["breaches"] if b["limit"] == "speed") == pytest.approx(report["figures"]["max_speed_mps"], rel=1e-6)
    preview = droneshow("preview", str(tmp_path / "show"), "-o", str(tmp_path / "p.html"), "--cdn")
    assert preview.returncode == 0, preview.stderr
    assert (tmp_path / "p.html").stat().st_size > 10_000


@needs_fixtures
@pytest.mark.parametrize("name", sorted(INVALID))
def test_an_invalid_fixture_is_refused_in_one_line(name, tmp_path):
    run = droneshow("import", str(FIXTURES / name), "--origin", "47.4,8.5,500", "-o", str(tmp_path / "show"))
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and INVALID[name] in lines[0], run.stderr
    assert not (tmp_path / "show").exists()


def _hover_skyb(version: int = 2) -> bytes:
    """A valid file of our own encoder: one drone climbing 3 m in 3 s and hovering."""
    from fleet.skybrush.convert import drone_skyb

    t = np.arange(0, 5.0, 0.04)
    z = np.clip(t, 0, 3) ** 2 * (9 - 2 * np.clip(t, 0, 3)) / 9  # smooth 0 -> 3 m
    data = drone_skyb(np.column_stack([np.zeros_like(t), np.zeros_like(t), z]), np.full((t.size, 3), 200, dtype=np.uint8), 0.04)
    return data[:4] + bytes([version]) + data[5:]


@pytest.mark.parametrize(
    "damage, expected",
    [
        (lambda d: d[:-7], "truncated"),
        (lambda d: d[:20] + bytes([d[20] ^ 0x10]) + d[21:], "CRC32 mismatch"),
        (lambda d: _hover_skyb(version=3), "unknown .skyb version 3"),
        (lambda d: b"SKYB" + d[4:], "no 'skyb' magic"),
    ],
    ids=["truncated-block", "wrong-crc", "unknown-version", "not-skyb"],
)
def test_a_damaged_skyb_is_one_line_naming_the_file_and_exit_2(damage, expected, tmp_path):
    good = _hover_skyb()
    (tmp_path / "good.skyb").write_bytes(good)
    assert droneshow("import", str(tmp_path / "good.skyb"), "--origin", "47.4,8.5,500", "-o", str(tmp_path / "ok")).returncode == 0
    bad = tmp_path / "bad.skyb"
    bad.write_bytes(damage(good))
    run = droneshow("import", str(bad), "--origin", "47.4,8.5,500", "-o", str(tmp_path / "show"))
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and expected in lines[0], run.stderr


def _skyc(show: dict) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("show.json", json.dumps(show))
    return buffer.getvalue()


@pytest.mark.parametrize(
    "content, expected",
    [
        (b"PK\x03\x04 this is not a zip archive", "not a readable ZIP archive"),
        (_skyc({"version": 2, "swarm": {"drones": []}}), "unknown version 2"),
        (_skyc({"version": 1, "swarm": {"drones": [{"settings": {}}]}}), "swarm.drones[0].settings.trajectory: missing"),
        (_skyc({"version": 1, "swarm": {"drones": [{"settings": {"trajectory": {"version": 1, "points": [[0, [0, 0]]]}}}]}}),
         "points[0][1]: must be [x, y, z]"),
    ],
    ids=["corrupt-zip", "unknown-version", "no-trajectory", "bad-point"],
)
def test_a_bad_skyc_is_one_line_naming_the_file_and_exit_2(content, expected, tmp_path):
    bad = tmp_path / "bad.skyc"
    bad.write_bytes(content)
    run = droneshow("import", str(bad), "--origin", "47.4,8.5,500", "-o", str(tmp_path / "show"))
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and expected in lines[0], run.stderr


def test_verify_lists_each_breach_by_drone_pair_and_moment(tmp_path):
    """Drone 0 hovers at (0, 0, 5); drone 1 crosses 1 m from it at 5 m/s, from X = -10 to 10 m in 4 s."""
    white = base64.b64encode(bytes([7, 0x80 | 0x7F, 0x7F])).decode()  # SET_WHITE for (127 + 127 * 128) x 20 ms
    drones = [
        {"type": "generic", "settings": {"trajectory": {"version": 1, "points": [[0, [0, 0, 5], []], [4, [0, 0, 5], []]]},
                                          "lights": {"version": 1, "data": white}}},
        {"type": "generic", "settings": {"trajectory": {"version": 1, "points": [[0, [-10, 1, 5], []], [4, [10, 1, 5], []]]}}},
    ]  # fmt: skip
    show = {"version": 1, "environment": {"type": "outdoor", "location": {"origin": [8.5, 47.4, 500], "orientation": 0}},
            "swarm": {"drones": drones}}  # fmt: skip
    (tmp_path / "cross.skyc").write_bytes(_skyc(show))
    run = droneshow("import", str(tmp_path / "cross.skyc"), "-o", str(tmp_path / "show"))
    assert run.returncode == 0, run.stderr
    assert (load(tmp_path / "show").colors[:, 0] == 255).all()
    verify = droneshow("verify", str(tmp_path / "show"), "--json")
    assert verify.returncode == 1
    breaches = json.loads(verify.stdout)["breaches"]
    separation = [b for b in breaches if b["limit"] == "separation"]
    assert len(separation) == 1 and separation[0]["drones"] == [0, 1]
    # |X| < sqrt(2.5^2 - 1^2) = 2.291 m while X = -10 + 5 t: from 1.542 s to 2.458 s, closest 1 m at 2 s
    assert separation[0]["start_s"] == pytest.approx(1.542, abs=0.041) and separation[0]["end_s"] == pytest.approx(2.458, abs=0.041)
    assert separation[0]["worst"] == pytest.approx(1.0, abs=1e-6) and separation[0]["worst_s"] == pytest.approx(2.0, abs=1e-6)
    speed = [b for b in breaches if b["limit"] == "speed"]
    assert len(speed) == 1 and speed[0]["drones"] == [1] and speed[0]["worst"] == pytest.approx(5.0, rel=1e-6)
    assert speed[0]["start_s"] == pytest.approx(0.0, abs=0.041) and speed[0]["end_s"] == pytest.approx(4.0, abs=0.041)
    assert {b["drones"][0] for b in breaches if b["limit"] in ("accel", "jerk")} == {1}  # the abrupt start and stop
    text = droneshow("verify", str(tmp_path / "show")).stdout
    assert "separation  drones 0 and 1" in text and "speed       drone 1" in text


def test_a_bundle_without_origin_asks_for_one(tmp_path):
    (tmp_path / "a.skyb").write_bytes(_hover_skyb())
    run = droneshow("import", str(tmp_path), "-o", str(tmp_path / "show"))
    assert run.returncode == 2 and "--origin" in run.stderr and len(run.stderr.strip().splitlines()) == 1


@needs_fixtures
def test_a_foreign_show_with_velocity_steps_exports_back_within_2_cm(tmp_path, libskybrush_sampler):
    """real_show.skyb turns sharp corners 180 m from its origin (6 mm units): the cubic spline cannot
    follow a corner, so the export falls back to straight segments there."""
    assert droneshow("import", str(FIXTURES / "real_show.skyb"), "--origin", "47.4,8.5,500", "-o", str(tmp_path / "show")).returncode == 0
    show = load(tmp_path / "show")
    assert json.loads((tmp_path / "show" / "report.json").read_text())["figures"]["max_accel_mps2"] > 10  # corners
    run = droneshow("export", str(tmp_path / "show"), "-o", str(tmp_path / "out"))
    assert run.returncode == 0, run.stderr
    peer, colors, _ = sample_with_libskybrush(libskybrush_sampler, [tmp_path / "out" / "drone_0000.skyb"], show.dt, show.positions.shape[0])
    assert np.linalg.norm(peer - skybrush_frame(show.positions), axis=2).max() <= 0.02
    assert np.abs(colors - show.colors.astype(np.int64)).max() <= 1
