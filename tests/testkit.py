"""Helpers every test directory shares: the repository root, free loopback ports, bounded waits and the
``droneshow`` command line run as a subprocess (``python -m gcs.cli``)."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing holds right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


async def wait_until(condition: Callable[[], bool], timeout_s: float = 5.0, every_s: float = 0.01) -> None:
    """Poll ``condition`` until it holds; TimeoutError after ``timeout_s`` (for state without a change notification)."""
    async with asyncio.timeout(timeout_s):
        while not condition():
            await asyncio.sleep(every_s)


def run_droneshow(*args: str, timeout_s: float) -> subprocess.CompletedProcess:
    """Run ``droneshow ARGS`` to its end (at most ``timeout_s``), capturing its text output."""
    return subprocess.run([sys.executable, "-m", "gcs.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout_s)


async def start_droneshow(*args: str, stdin=asyncio.subprocess.DEVNULL, merge_stderr: bool = True) -> asyncio.subprocess.Process:
    """Start ``droneshow ARGS`` with its output on a pipe (stderr into stdout when ``merge_stderr``)."""
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", *args, cwd=REPO, stdin=stdin, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT if merge_stderr else asyncio.subprocess.PIPE,
    )  # fmt: skip


@contextlib.asynccontextmanager
async def reaped(process: asyncio.subprocess.Process):
    """``process`` for the block; killed and waited for on the way out if it still runs."""
    try:
        yield process
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()


async def droneshow_output(*args: str, timeout_s: float) -> tuple[int, str, str]:
    """Run ``droneshow ARGS`` to its end (at most ``timeout_s``): exit code, stdout and stderr."""
    process = await start_droneshow(*args, merge_stderr=False)
    out, err = await asyncio.wait_for(process.communicate(), timeout_s)
    return process.returncode, out.decode(), err.decode()
