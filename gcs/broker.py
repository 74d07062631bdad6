"""A local MQTT broker for rehearsals and tests: the Debian ``mosquitto`` on a free loopback port,
password-protected (``allow_anonymous false``), as the stations of a field show would find theirs."""

from __future__ import annotations

import getpass
import shutil
import socket
import subprocess
import time
from pathlib import Path

from planner.errors import InputError

SBIN = Path("/usr/sbin")
"""Where the Debian package puts the broker, which is not on every user's PATH."""
START_TIMEOUT_S = 10.0
STOP_TIMEOUT_S = 5.0


class BrokerMissing(InputError):
    """The mosquitto package is not installed; the message says how to install it."""


def find_program(name: str) -> str:
    """The path of mosquitto program ``name`` on PATH or in /usr/sbin; :class:`BrokerMissing` otherwise."""
    found = shutil.which(name) or shutil.which(name, path=str(SBIN))
    if found is None:
        raise BrokerMissing(f"{name} not found on PATH or in {SBIN}: install the mosquitto package "
                            "(Debian/Ubuntu: sudo apt-get install mosquitto)")
    return found


class Mosquitto:
    """mosquitto listening on 127.0.0.1 at a free port, with one login per entry of ``users``, its
    configuration, password file and log in ``directory``. ``start()`` returns once it listens."""

    def __init__(self, directory: Path, users: dict[str, str]) -> None:
        self.directory = Path(directory)
        self.program = find_program("mosquitto")
        passwd = find_program("mosquitto_passwd")
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            self.port = probe.getsockname()[1]
        passwords = self.directory / "passwords"
        for k, (user, password) in enumerate(users.items()):
            flags = ["-c"] if k == 0 else []
            subprocess.run([passwd, *flags, "-b", str(passwords), user, password], check=True, capture_output=True,
                           timeout=10)
        passwords.chmod(0o600)
        self.config = self.directory / "mosquitto.conf"
        self.config.write_text(
            f"listener {self.port} 127.0.0.1\nallow_anonymous false\npassword_file {passwords}\n"
            f"persistence false\nuser {getpass.getuser()}\nlog_dest file {self.directory / 'mosquitto.log'}\n"
        )
        self.process: subprocess.Popen | None = None

    def start(self, timeout_s: float = START_TIMEOUT_S) -> None:
        self.process = subprocess.Popen([self.program, "-c", str(self.config)], stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"mosquitto exited with {self.process.returncode}: {self.log()}")
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.05)  # polling the port until the broker listens, bounded by the deadline
        self.stop()
        raise TimeoutError(f"mosquitto did not listen on {self.port} within {timeout_s} s")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=STOP_TIMEOUT_S)
        self.process = None

    def log(self) -> str:
        path = self.directory / "mosquitto.log"
        return path.read_text() if path.exists() else ""

    def __enter__(self) -> Mosquitto:
        self.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()
