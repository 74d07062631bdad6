"""``droneshow upload SHOWDIR --fleet FLEET.yaml`` against ``droneshow sitl``: two real processes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys

from planner.show import ShowPlan, save_show

from showkit import small_plan
from testkit import REPO

CAPTURE = REPO / "tests" / "data" / "rtcm" / "pygpsdata-RTCM3.log"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_upload_command_verifies_every_drone_of_a_separate_simulator(tmp_path):
    n = 8
    p = small_plan(n)
    show_dir = tmp_path / "show"
    save_show(show_dir, ShowPlan(p.name, p.show_id, p.dt, p.positions, p.colors, p.takeoff, p.origin, p.heading_deg, p.phases, p.policy))
    port = _free_udp_port()
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text(f'bind: "127.0.0.1:{port}"\nexpected_drones: {n}\ndiscover_timeout_s: 20\nrtk_source: "file:{CAPTURE}"\n')
    sitl = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "sitl", "--show", str(show_dir), "--gcs", f"127.0.0.1:{port}", "--base-port", "0"],
        cwd=REPO, stdout=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        assert "ready" in sitl.stdout.readline()
        run = subprocess.run(
            [sys.executable, "-m", "gcs.cli", "upload", str(show_dir), "--fleet", str(fleet), "--no-ui"],
            cwd=REPO, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        os.killpg(sitl.pid, signal.SIGINT)
        sitl.wait(timeout=30)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert f"{n} verified by CRC32" in run.stdout and "upload: all verified" in run.stdout
