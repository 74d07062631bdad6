"""Shared helpers for the operator-experience tests: recorded rich output, a real mosquitto broker."""

from __future__ import annotations

import asyncio
import getpass
import io
import shutil
import socket
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from rich.console import Console

RTCM_CAPTURE = Path(__file__).resolve().parents[1] / "data" / "rtcm" / "pygpsdata-RTCM3.log"
needs_mosquitto = pytest.mark.skipif(shutil.which("mosquitto") is None or shutil.which("mosquitto_passwd") is None,
                                     reason="the mosquitto broker is not installed (apt-get install mosquitto)")


def recording_console(width: int = 140) -> Console:
    """A terminal-like console whose output is recorded (``export_text``) instead of shown."""
    return Console(record=True, width=width, file=io.StringIO(), force_terminal=True, color_system="truecolor")


async def wait_for_output(console: Console, predicate: Callable[[str], bool], timeout_s: float) -> str:
    """The first recorded frame text (since the last call) that satisfies ``predicate``; TimeoutError otherwise."""
    async with asyncio.timeout(timeout_s):
        while True:
            text = console.export_text(clear=True)
            if text and predicate(text):
                return text
            await asyncio.sleep(0.02)  # the console has no change notification; poll it, bounded by the timeout


class Mosquitto:
    """A real mosquitto broker on a free loopback port, password-protected (``allow_anonymous false``)."""

    def __init__(self, directory: Path, users: dict[str, str]) -> None:
        self.directory = directory
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        passwords = directory / "passwords"
        for k, (user, password) in enumerate(users.items()):
            flags = ["-c"] if k == 0 else []
            subprocess.run(["mosquitto_passwd", *flags, "-b", str(passwords), user, password], check=True,
                           capture_output=True, timeout=10)
        passwords.chmod(0o600)
        self.config = directory / "mosquitto.conf"
        self.config.write_text(
            f"listener {self.port} 127.0.0.1\nallow_anonymous false\npassword_file {passwords}\n"
            f"persistence false\nuser {getpass.getuser()}\nlog_dest file {directory / 'mosquitto.log'}\n"
        )
        self.process: subprocess.Popen | None = None

    def start(self, timeout_s: float = 10.0) -> None:
        self.process = subprocess.Popen(["mosquitto", "-c", str(self.config)], stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"mosquitto exited with {self.process.returncode}: {self.log()}")
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.05)  # polling the port until the broker listens, bounded by the deadline
        raise TimeoutError(f"mosquitto did not listen on {self.port} within {timeout_s} s")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=5)
        self.process = None

    def log(self) -> str:
        path = self.directory / "mosquitto.log"
        return path.read_text() if path.exists() else ""
