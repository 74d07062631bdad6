"""Bad operator input is refused with one line and exit code 2 before anything reaches a listening drone."""

from __future__ import annotations

import dataclasses
import os

import pytest
import yaml

from fleet import showfile
from gcs.upload import upload_file
from reliability_kit import REPO, station, workflow
from testkit import droneshow_output
from sitl.fleet import SimFleet

CLI_TIMEOUT_S = 60.0


def fleet_file(tmp_path, sim: SimFleet, **overrides) -> str:
    """A fleet file that pins every simulated drone to its slot, with ``overrides`` laid over it."""
    raw = {
        "bind": "127.0.0.1:0",
        "expected_drones": sim.n,
        "discover_timeout_s": 5,
        "drones": [{"slot": k, "endpoint": f"{h}:{p}", "sysid": v.system_id} for k, ((h, p), v) in enumerate(zip(sim.endpoints, sim.vehicles))],
        **overrides,
    }
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def bad_show_yaml(tmp_path) -> str:
    show = yaml.safe_load((REPO / "config" / "shows" / "demo.yaml").read_text())
    show["takeoff"]["spacing_m"] = "three"
    path = tmp_path / "bad-show.yaml"
    path.write_text(yaml.safe_dump(show))
    return str(path)


def bad_showdir(tmp_path) -> str:
    showdir = tmp_path / "showdir"
    showdir.mkdir()
    (showdir / "show.json").write_text('{"name": "x", "show_id": ')
    return str(showdir)


def edited_showdir(tmp_path) -> str:
    """A SHOWDIR as plan-show writes it (the demo for 10 drones), then one trajectory point moved by 1 m."""
    import numpy as np

    from planner.show import plan_show, save_show

    showdir = tmp_path / "edited"
    save_show(showdir, plan_show(REPO / "config" / "shows" / "demo.yaml", 10))
    with np.load(showdir / "show.npz") as arrays:
        data = dict(arrays)
    data["positions"][100, 1, 0] += 1.0
    np.savez(showdir / "show.npz", **data)
    return str(showdir)


def assert_refused(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert all(word in lines[0] for word in words), lines[0]


CASES = {
    "fleet file, bad key": (lambda tmp, sim: ["upload", bad_showdir(tmp), "--fleet", fleet_file(tmp, sim, bind="127.0.0.1:99999")], ["bind"]),
    "fleet file, unknown key": (lambda tmp, sim: ["upload", bad_showdir(tmp), "--fleet", fleet_file(tmp, sim, bogus=1)], ["bogus"]),
    "show directory, broken show.json": (lambda tmp, sim: ["upload", bad_showdir(tmp), "--fleet", fleet_file(tmp, sim)], ["showdir", "not a show directory"]),
    "show YAML, bad value": (lambda tmp, sim: ["fly", bad_show_yaml(tmp), "--fleet", fleet_file(tmp, sim), "--no-ui"], ["spacing_m"]),
    "reattach, show YAML, bad value": (lambda tmp, sim: ["reattach", bad_show_yaml(tmp), "--fleet", fleet_file(tmp, sim), "--no-ui"],
                                       ["spacing_m"]),
    "fly, show directory edited after planning": (lambda tmp, sim: ["fly", edited_showdir(tmp), "--fleet", fleet_file(tmp, sim), "--no-ui"],
                                                  ["edited", "does not match show.json's show_id"]),
    "reattach, show directory with --generate": (lambda tmp, sim: ["reattach", bad_showdir(tmp), "--generate", "5", "--fleet",
                                                                   fleet_file(tmp, sim), "--no-ui"], ["planned show directory", "--generate"]),
    "reattach, fleet file, unknown key": (lambda tmp, sim: ["reattach", bad_show_yaml(tmp), "--fleet", fleet_file(tmp, sim, bogus=1)],
                                          ["bogus"]),
}


@pytest.mark.parametrize("case", list(CASES))
async def test_bad_input_is_one_line_exit_2_and_no_drone_hears_anything(tmp_path, case):
    make_args, words = CASES[case]
    async with SimFleet(2, gcs=("127.0.0.1", 9), record=False) as sim:
        code, _, err = await droneshow_output(*make_args(tmp_path, sim), timeout_s=CLI_TIMEOUT_S)
        assert_refused(code, err, *words)
        assert all(v.codec.received == 0 and v.rejected == 0 for v in sim.vehicles)


async def test_a_bad_fault_file_is_refused_by_the_simulator_with_one_line(tmp_path):
    faults = tmp_path / "faults.yaml"
    faults.write_text("fleet:\n  link:\n    loss_up: 1.5\n")
    code, out, err = await droneshow_output("sitl", "--drones", "2", "--faults", str(faults), timeout_s=CLI_TIMEOUT_S)
    assert_refused(code, err, "fleet.link.loss_up")
    assert "ready" not in out


async def test_rehearse_refuses_a_bad_fault_file_before_starting_anything(tmp_path):
    faults = tmp_path / "faults.yaml"
    faults.write_text("fleet:\n  link:\n    loss_up: 1.5\n")
    code, out, err = await droneshow_output("rehearse", "--no-ui", "--no-stdin", "--drones", "10", "--faults", str(faults), timeout_s=CLI_TIMEOUT_S)
    assert_refused(code, err, "loss_up")
    assert "[sitl]" not in out + err


async def test_a_fleet_file_whose_key_others_can_read_is_refused(tmp_path):
    key = tmp_path / "fleet.key"
    key.write_bytes(os.urandom(32))
    os.chmod(key, 0o644)
    async with SimFleet(1, gcs=("127.0.0.1", 9), record=False) as sim:
        code, _, err = await droneshow_output("upload", bad_showdir(tmp_path), "--fleet", fleet_file(tmp_path, sim, signing_key_file="fleet.key"), timeout_s=CLI_TIMEOUT_S)
        assert_refused(code, err, "group/others")
        assert sim.vehicles[0].codec.received == 0


async def test_a_signing_key_given_to_fly_that_others_can_read_is_refused_before_planning(tmp_path):
    key = tmp_path / "operator.key"
    key.write_bytes(os.urandom(32))
    os.chmod(key, 0o644)
    async with SimFleet(1, gcs=("127.0.0.1", 9), record=False) as sim:
        code, out, err = await droneshow_output("fly", bad_show_yaml(tmp_path), "--fleet", fleet_file(tmp_path, sim),
                                         "--signing-key", str(key), "--no-ui", timeout_s=CLI_TIMEOUT_S)
        assert_refused(code, err, "group/others")
        assert "spacing_m" not in err  # the key is checked before the (bad) show is planned
        assert sim.vehicles[0].codec.received == 0


async def test_a_drone_holding_a_show_file_of_another_show_blocks_the_go():
    n, stranger = 4, 1
    async with station(n) as (link, sim, assets):
        flow = workflow(link, assets, n)
        mapping = await flow.discover()
        assert len((await flow.upload(mapping)).verified) == n
        drone = next(d for d, slot in mapping.slots.items() if slot == stranger)
        other = showfile.decode(assets.files[stranger])
        other.header = dataclasses.replace(other.header, show_id=other.header.show_id ^ 0xFFFF)
        await upload_file(link, drone, showfile.encode(other))  # same slot, same path, another show
        await flow.set_start_time(await flow.set_show_params(list(mapping.slots)))
        report = await flow.preflight(mapping)
        assert not report.go
        assert [row.slot for row in report.failing] == [stranger]
        assert "show CRC" in "; ".join(report.failing[0].reasons)
        assert flow.cleared_to_fly(report) == []
