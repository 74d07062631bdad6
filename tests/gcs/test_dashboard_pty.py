"""``droneshow rehearse`` with the dashboard on a real pseudo-terminal: keys reach the workflow
(land one slot, typed and confirmed, then abort)."""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios

import pytest

from gcs.flightlog import read_flight_log

from showkit import REPO, ring_show_yaml


@pytest.mark.slow
async def test_the_operator_aborts_a_rehearsal_with_the_dashboards_keys(tmp_path):
    show, log_path = tmp_path / "short.yaml", tmp_path / "flight.jsonl"
    show.write_text(ring_show_yaml("short", 12, hold_s=20, allow_exclude=True, rtk_loss="hold"))
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 160, 0, 0))
    rehearsal = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "rehearse", str(show), "--drones", "10", "--log", str(log_path)],
        cwd=REPO, stdin=slave, stdout=slave, stderr=slave, start_new_session=True,
    )
    os.close(slave)
    screen = bytearray()
    loop = asyncio.get_running_loop()
    changed = asyncio.Event()

    def readable() -> None:
        try:
            screen.extend(os.read(master, 65536))
        except OSError:  # the child closed the terminal
            loop.remove_reader(master)
        changed.set()

    async def wait_for_screen(text: bytes, timeout_s: float) -> None:
        async with asyncio.timeout(timeout_s):
            while text not in screen:
                changed.clear()
                await changed.wait()

    loop.add_reader(master, readable)
    try:
        await wait_for_screen(b"phase show", 90)
        os.write(master, b"s3")  # land the drone of show slot 3: type the slot, Enter, confirm
        await wait_for_screen(b"Land which show slot? 3_", 10)
        os.write(master, b"\r")
        await wait_for_screen(b"Confirm LAND of slot 3?", 10)
        os.write(master, b"y")
        await wait_for_screen(b"LAND 3 sent", 10)
        await wait_for_screen(b"acknowledged", 10)  # the workflow's "land: 1/1 acknowledged" (rich colours the figures)
        os.write(master, b"a")
        await wait_for_screen(b"Confirm ABORT", 10)
        os.write(master, b"y")
        await wait_for_screen(b"ABORT sent", 10)
        async with asyncio.timeout(90):
            while rehearsal.poll() is None:
                changed.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(changed.wait(), 1.0)
    finally:
        loop.remove_reader(master)
        if rehearsal.poll() is None:
            rehearsal.kill()
        rehearsal.wait(timeout=10)
        os.close(master)
    records = read_flight_log(log_path).records
    commands = [r for r in records if r["kind"] == "command"]
    assert [(c["command"], c["source"]) for c in commands] == [("land 3", "dashboard"), ("abort", "dashboard")]
    between = records[records.index(commands[0]):records.index(commands[1])]
    land_acks = {r["drone"] for r in between if r["kind"] == "ack" and r["command"] == 21}  # MAV_CMD_NAV_LAND
    assert len(land_acks) == 1  # only the one drone landed before the abort
    assert b"ABORT by operator" in screen
