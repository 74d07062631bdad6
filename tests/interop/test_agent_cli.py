"""``droneshow agent`` refuses bad arguments with one line and exit 2, before it flies anything."""

from __future__ import annotations

import subprocess
import sys

import pytest
from testkit import REPO

pytest.importorskip("mavsdk")



def test_bad_agent_arguments_are_one_line_and_exit_2():
    for args in (["--autopilot", "ttyAMA0"], ["--autopilot", "udpout://127.0.0.1:1", "--gcs", "nowhere"],
                 ["--autopilot", "udpout://127.0.0.1:1", "--param", "COM_OBL_RC_ACT=land"],
                 ["--autopilot", "serial:///dev/no-such-uart:921600"],
                 ["--autopilot", "udpout://127.0.0.1:1", "--system-id", "256"], ["--autopilot", "udpout://127.0.0.1:1", "--system-id", "0"]):  # fmt: skip
        run = subprocess.run([sys.executable, "-m", "gcs.cli", "agent", *args], cwd=REPO, capture_output=True, text=True, timeout=30)
        assert run.returncode == 2, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1 and run.stderr.startswith("droneshow agent: error: --")


def test_rehearse_agents_needs_the_stock_autopilot_simulation_or_says_so():
    from importlib.util import find_spec

    if find_spec("sitl.stock") is not None:
        pytest.skip("this build has the stock-autopilot simulation")
    run = subprocess.run([sys.executable, "-m", "gcs.cli", "rehearse", "--agents", "--no-ui"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "--agents" in run.stderr and len(run.stderr.strip().splitlines()) == 1
