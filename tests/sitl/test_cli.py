"""``droneshow sitl`` as a subprocess: ready line, telemetry on loopback, record on SIGINT, input errors."""

import asyncio
import re
import signal
import sys

import numpy as np

from fleet.stage import ShowStage

READY = re.compile(r"sitl: (\d+) drones ready on 127\.0\.0\.1 ports (\d+)-(\d+)")


async def test_sitl_command_reports_ready_streams_and_writes_the_record_on_sigint(peer, tmp_path):
    record = tmp_path / "truth.npz"
    host, port = peer.address
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--drones", "4", "--base-port", "0", "--gcs", f"{host}:{port}",
        "--record", str(record), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        line = (await asyncio.wait_for(process.stdout.readline(), 20.0)).decode()
        match = READY.match(line)
        assert match and match.group(1) == "4", line
        senders = set()
        while len(senders) < 4:
            message = await peer.expect("HEARTBEAT", since=peer.mark(), timeout_s=5.0)
            senders.add(message.get_srcSystem())
        assert senders == {1, 2, 3, 4}
        process.send_signal(signal.SIGINT)
        assert await asyncio.wait_for(process.wait(), 10.0) == 0
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    truth = np.load(record)
    assert truth["positions"].shape[1:] == (4, 3) and truth["positions"].shape[0] == len(truth["gps_time_s"])
    assert np.all(np.diff(truth["gps_time_s"]) > 0)
    assert abs(np.median(np.diff(truth["gps_time_s"])) - 0.04) < 0.005  # 25 Hz ground truth
    assert np.all(truth["stages"] == ShowStage.IDLE)


async def test_bad_fault_file_is_a_one_line_error_and_exit_code_2(tmp_path):
    faults = tmp_path / "f.yaml"
    faults.write_text("fleet:\n  link:\n    loss_up: 2\n")
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--faults", str(faults), "--base-port", "0", "--duration", "1",
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    _, err = await asyncio.wait_for(process.communicate(), 20.0)
    assert process.returncode == 2
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and "fleet.link.loss_up" in lines[0]


async def test_show_option_places_the_drones_on_the_shows_takeoff_spots_in_its_frame(tmp_path):
    from fleet.geo import show_to_enu
    from planner.show import ShowPlan, save_show, show_id_of

    takeoff = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    steps = 10
    positions = np.repeat(takeoff[None], steps, axis=0)
    colors = np.zeros((steps, 3, 3), np.uint8)
    plan = ShowPlan("t", show_id_of(positions, colors, takeoff), 0.04, positions, colors, takeoff, (47.0, 8.0, 400.0), 90.0, [], {})
    save_show(tmp_path / "show", plan)
    record = tmp_path / "truth.npz"
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--show", str(tmp_path / "show"), "--base-port", "0",
        "--gcs", "127.0.0.1:9", "--duration", "0.5", "--record", str(record),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    out, err = await asyncio.wait_for(process.communicate(), 20.0)
    assert process.returncode == 0, err.decode()
    assert READY.match(out.decode()).group(1) == "3"
    truth = np.load(record)
    assert np.allclose(truth["origin"], (47.0, 8.0, 400.0))
    # heading 90: the show's +x axis points south, +y east
    assert np.allclose(truth["positions"][0], show_to_enu(takeoff, 90.0), atol=1e-3)
    assert np.allclose(truth["positions"][0][1], (0.0, -4.0, 0.0), atol=1e-3)


async def test_shards_look_like_one_fleet_and_merge_their_records(peer, tmp_path):
    record = tmp_path / "truth.npz"
    host, port = peer.address
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--drones", "5", "--shards", "2", "--base-port", "0",
        "--gcs", f"{host}:{port}", "--record", str(record), stdout=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        line = (await asyncio.wait_for(process.stdout.readline(), 30.0)).decode()
        assert READY.match(line) and READY.match(line).group(1) == "5", line
        senders = {}
        while len(senders) < 5:
            message, addr = await _next_heartbeat(peer)
            senders[message.get_srcSystem()] = addr
        assert sorted(senders) == [1, 2, 3, 4, 5]
        assert len(set(senders.values())) == 5
        process.send_signal(signal.SIGINT)
        assert await asyncio.wait_for(process.wait(), 30.0) == 0
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    truth = np.load(record)
    assert truth["positions"].shape[1:] == (5, 3) and truth["stages"].shape[1] == 5
    # the grid of the whole fleet, not two grids: drone 3 (shard 1) sits at column 0 of row 1
    assert np.allclose(truth["positions"][0, 3], (0.0, 3.0, 0.0), atol=1e-6)


async def _next_heartbeat(peer):
    mark = peer.mark()
    await peer.expect("HEARTBEAT", since=mark, timeout_s=5.0)
    return next((m, a) for m, a in peer.received[mark:] if m.get_type() == "HEARTBEAT")
