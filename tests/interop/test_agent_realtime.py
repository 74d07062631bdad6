"""``droneshow agent --realtime``: the agent and MAVSDK's threads under SCHED_FIFO when permitted; one line and
normal priority when not, and the agent flies on either way (here: it gets ready against a simulated PX4)."""

from __future__ import annotations

import asyncio
import os
import resource
import shutil
import signal
import subprocess
import sys

import pytest

pytest.importorskip("mavsdk")
pytest.importorskip("sitl.stock")

from fleet.drone.realtime import REALTIME_PRIORITY
from sitl.fleet import SimFleet

from testkit import REPO

READY_TIMEOUT_S = 30.0


def _realtime_permitted() -> bool:
    return subprocess.run(["chrt", "-f", str(REALTIME_PRIORITY), "true"], capture_output=True).returncode == 0


def _without_realtime_rights() -> None:
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))  # enough for a user without CAP_SYS_NICE


async def _ready_agent(port: int, prefix: list[str], preexec_fn=None) -> tuple[asyncio.subprocess.Process, list[str]]:
    """An agent with ``--realtime`` for the simulated autopilot on ``port``, once it is ready; its stdout lines so far.
    numpy's BLAS starts no thread pool of its own (it would, at import, before the option is read: not the agent's)."""
    agent = await asyncio.create_subprocess_exec(
        *prefix, sys.executable, "-m", "gcs.cli", "agent", "--realtime", "--autopilot", f"udpout://127.0.0.1:{port}",
        "--listen", "127.0.0.1:0", "--gcs", "127.0.0.1:9", cwd=REPO, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE, stdin=asyncio.subprocess.DEVNULL, preexec_fn=preexec_fn,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
    )  # fmt: skip
    lines = []
    async with asyncio.timeout(READY_TIMEOUT_S):
        while not lines or " ready on " not in lines[-1]:
            line = await agent.stdout.readline()
            assert line, f"the agent exited before it was ready: {(await agent.stderr.read()).decode()}"
            lines.append(line.decode())
    return agent, lines


async def _stop(agent: asyncio.subprocess.Process) -> str:
    """SIGINT the agent; its stderr."""
    agent.send_signal(signal.SIGINT)
    async with asyncio.timeout(15.0):
        _, stderr = await agent.communicate()
    return stderr.decode()


async def test_refused_realtime_scheduling_is_one_line_and_the_agent_runs_on_at_normal_priority():
    if os.geteuid() == 0 and shutil.which("setpriv") is None:
        pytest.skip("root without setpriv: cannot take CAP_SYS_NICE away from the agent")
    prefix = ["setpriv", "--bounding-set=-sys_nice"] if os.geteuid() == 0 else []
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="px4") as fleet:
        agent, _ = await _ready_agent(fleet.endpoints[0][1], prefix, _without_realtime_rights)
        threads = os.listdir(f"/proc/{agent.pid}/task")
        policies = {os.sched_getscheduler(int(tid)) for tid in threads}
        stderr = await _stop(agent)
    assert policies == {os.SCHED_OTHER}
    assert stderr.count("\n") == 1 and stderr.startswith("droneshow agent: real-time scheduling") and "normal priority" in stderr


async def test_permitted_realtime_scheduling_covers_the_setpoint_loop_and_every_thread_mavsdk_starts():
    if not _realtime_permitted():
        pytest.skip(f"SCHED_FIFO {REALTIME_PRIORITY} is not permitted here")
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="px4") as fleet:
        agent, lines = await _ready_agent(fleet.endpoints[0][1], [])
        threads = os.listdir(f"/proc/{agent.pid}/task")
        policies = {os.sched_getscheduler(int(tid)) for tid in threads}
        priorities = {os.sched_getparam(int(tid)).sched_priority for tid in threads}
        stderr = await _stop(agent)
    assert len(threads) >= 3  # the loop's and MAVSDK's own
    assert policies == {os.SCHED_FIFO} and priorities == {REALTIME_PRIORITY}
    assert any(f"real-time scheduling SCHED_FIFO {REALTIME_PRIORITY}" in line for line in lines) and "error" not in stderr
