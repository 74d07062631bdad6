"""``droneshow export``: libskybrush reads every exported .skyb and plays it within 2 cm and one colour
step of the plan at every 25 Hz sample; the .skyc imports back to the same plan."""

from __future__ import annotations

import json
import zipfile


import numpy as np
import pytest

from skybrushkit import droneshow, sample_with_libskybrush

DRONES = 25


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo show planned for DRONES drones, and its export."""
    root = tmp_path_factory.mktemp("demo")
    planned = droneshow("plan-show", "-o", str(root / "show"), "--drones", str(DRONES))
    assert planned.returncode == 0, planned.stderr
    exported = droneshow("export", str(root / "show"), "--format", "skyb", "-o", str(root / "skyb"))
    assert exported.returncode == 0, exported.stderr
    from planner.show import load_show

    return load_show(root / "show"), root


def skybrush_frame(positions: np.ndarray) -> np.ndarray:
    """droneshow's show frame (x right of the heading, y along it) in Skybrush's (X along it, Y to the left)."""
    return np.stack([positions[..., 1], -positions[..., 0], positions[..., 2]], axis=-1)


def test_libskybrush_plays_every_exported_file_within_2_cm_and_one_colour_step(demo, libskybrush_sampler):
    plan, root = demo
    files = sorted((root / "skyb").glob("*.skyb"))
    assert [f.name for f in files] == [f"drone_{k:04d}.skyb" for k in range(DRONES)]
    assert all(f.read_bytes()[:6] == b"skyb\x02\x01" for f in files)  # version 2, CRC32 feature
    steps = plan.positions.shape[0]
    positions, colors, has_lights = sample_with_libskybrush(libskybrush_sampler, files, plan.dt, steps)
    error = np.linalg.norm(positions - skybrush_frame(plan.positions), axis=2)
    assert error.max() <= 0.02, f"worst {error.max():.4f} m at sample {np.unravel_index(error.argmax(), error.shape)}"
    assert has_lights.all()
    assert np.abs(colors - plan.colors.astype(np.int64)).max() <= 1
    assert len(np.unique(plan.colors.reshape(-1, 3), axis=0)) > 10  # the plan fades: the comparison is not trivial


def test_the_skyc_names_the_show_place_and_every_drone(demo):
    plan, root = demo
    with zipfile.ZipFile(root / "skyb" / "show.skyc") as archive:
        show = json.loads(archive.read("show.json"))
    assert show["version"] == 1
    lon, lat, alt = show["environment"]["location"]["origin"]
    assert (lat, lon, alt) == pytest.approx(plan.origin) and show["environment"]["location"]["orientation"] == plan.heading_deg
    drones = show["swarm"]["drones"]
    assert len(drones) == DRONES
    home = np.array([d["settings"]["home"] for d in drones])
    assert np.abs(home - skybrush_frame(plan.positions[0])).max() <= 1e-4
    assert all(d["settings"]["trajectory"]["version"] == 1 and d["settings"]["lights"]["version"] == 1 for d in drones)
    assert all(len(p[2]) == 2 for d in drones for p in d["settings"]["trajectory"]["points"][1:])  # cubic segments


def test_a_skyc_written_by_export_imports_back_within_2_cm(demo, tmp_path):
    plan, root = demo
    run = droneshow("import", str(root / "skyb" / "show.skyc"), "-o", str(tmp_path / "back"))
    assert run.returncode == 0, run.stderr
    from planner.show import load_show

    back = load_show(tmp_path / "back")
    assert back.positions.shape == plan.positions.shape and back.dt == plan.dt
    assert np.linalg.norm(back.positions - plan.positions, axis=2).max() <= 0.02
    assert np.abs(back.colors.astype(np.int64) - plan.colors).max() <= 1
    assert back.origin == pytest.approx(plan.origin) and back.heading_deg == plan.heading_deg
    np.testing.assert_allclose(back.takeoff, plan.takeoff, atol=0.02)


def test_the_folder_of_skyb_files_imports_as_libskybrush_reads_it(demo, tmp_path, libskybrush_sampler):
    plan, root = demo
    run = droneshow("import", str(root / "skyb"), "--origin", "47.4,8.5,500", "--heading", "30", "-o", str(tmp_path / "back"))
    assert run.returncode == 0, run.stderr
    from planner.show import load_show

    back = load_show(tmp_path / "back")
    files = sorted((root / "skyb").glob("*.skyb"))
    peer, peer_colors, _ = sample_with_libskybrush(libskybrush_sampler, files, back.dt, back.positions.shape[0])
    assert np.abs(skybrush_frame(back.positions) - peer).max() <= 0.001  # our decoder against libskybrush's, float32
    assert np.abs(back.colors.astype(np.int64) - peer_colors).max() <= 1
    assert back.origin == (47.4, 8.5, 500.0) and back.heading_deg == 30.0


def test_verify_finds_no_breach_in_the_planned_show(demo):
    _, root = demo
    run = droneshow("verify", str(root / "show"))
    assert run.returncode == 0, run.stdout
    assert run.stdout.splitlines()[-1].split() == ["verdict", "OK"]
