"""A local MQTT broker for rehearsals and tests, password-protected on a free loopback port as the
stations of a field show would find theirs: the Debian ``mosquitto`` when it is installed, else amqtt
(an asyncio broker that pip installs with the ``dev`` extra). ``DRONESHOW_BROKER`` names one of them
to use it and no other."""

from __future__ import annotations

import abc
import getpass
import importlib.metadata
import importlib.util
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import yaml

from planner.errors import InputError

SBIN = Path("/usr/sbin")
"""Where the Debian package puts the broker, which is not on every user's PATH."""
BROKER_ENV = "DRONESHOW_BROKER"
"""Names the broker to use (``mosquitto`` or ``amqtt``) instead of the first one installed."""
START_TIMEOUT_S = 20.0
"""amqtt takes 2 s to import and listen on a 2-core machine running the test suite; ten times that is a hang."""
STOP_TIMEOUT_S = 5.0
LOG_NAME = "broker.log"


class BrokerMissing(InputError):
    """No usable broker is installed; the message says how to install one."""


def find_program(name: str) -> str:
    """The path of mosquitto program ``name`` on PATH or in /usr/sbin; :class:`BrokerMissing` otherwise."""
    found = shutil.which(name) or shutil.which(name, path=str(SBIN))
    if found is None:
        raise BrokerMissing(f"{name} not found on PATH or in {SBIN}: install the mosquitto package "
                            "(Debian/Ubuntu: sudo apt-get install mosquitto)")
    return found


def _free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class LocalBroker(abc.ABC):
    """A broker process listening on 127.0.0.1 at a free port, with one login per entry of ``users``
    and no anonymous access, its configuration, password file and log in ``directory``.
    ``start()`` returns once it listens; subclasses say how it is configured and run."""

    name = "broker"

    def __init__(self, directory: Path, users: dict[str, str]) -> None:
        self.directory = Path(directory)
        self.port = _free_tcp_port()
        self.process: subprocess.Popen | None = None

    @classmethod
    @abc.abstractmethod
    def describe(cls) -> str:
        """Which broker this is and where it runs from, in a few words; :class:`BrokerMissing` if absent."""

    @abc.abstractmethod
    def command(self) -> list[str]:
        """The command line that runs this broker in the foreground."""

    def start(self, timeout_s: float = START_TIMEOUT_S) -> None:
        with (self.directory / LOG_NAME).open("ab") as log:
            self.process = subprocess.Popen(self.command(), stdout=log, stderr=log, stdin=subprocess.DEVNULL,
                                            start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"{self.name} exited with {self.process.returncode}: {self.log()}")
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.05)  # polling the port until the broker listens, bounded by the deadline
        self.stop()
        raise TimeoutError(f"{self.name} did not listen on {self.port} within {timeout_s} s")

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
        path = self.directory / LOG_NAME
        return path.read_text(errors="replace") if path.exists() else ""

    def __enter__(self) -> LocalBroker:
        self.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()


class Mosquitto(LocalBroker):
    """The Debian mosquitto, with a mosquitto_passwd password file and ``allow_anonymous false``."""

    name = "mosquitto"

    def __init__(self, directory: Path, users: dict[str, str]) -> None:
        super().__init__(directory, users)
        self.program = find_program("mosquitto")
        passwd = find_program("mosquitto_passwd")
        passwords = self.directory / "passwords"
        for k, (user, password) in enumerate(users.items()):
            flags = ["-c"] if k == 0 else []
            subprocess.run([passwd, *flags, "-b", str(passwords), user, password], check=True, capture_output=True,
                           timeout=10)
        passwords.chmod(0o600)
        self.config = self.directory / "mosquitto.conf"
        self.config.write_text(
            f"listener {self.port} 127.0.0.1\nallow_anonymous false\npassword_file {passwords}\n"
            f"persistence false\nuser {getpass.getuser()}\nlog_dest stderr\n"
        )

    @classmethod
    def describe(cls) -> str:
        program = find_program("mosquitto")
        find_program("mosquitto_passwd")
        return f"mosquitto ({program})"

    def command(self) -> list[str]:
        return [self.program, "-c", str(self.config)]


AMQTT_HASH_COST = {"time_cost": 1, "memory_cost": 1024, "parallelism": 1}
"""Argon2 cost of the amqtt password file: the broker checks a login on its event loop, and the
library's default (64 MiB, 3 passes) takes seconds on a loaded 2-core machine, stalling every client
while a station connects. 1 MiB and 1 pass take about 10 ms; the file lives in a private directory
for one rehearsal and holds logins made for it."""


class Amqtt(LocalBroker):
    """amqtt, run as ``python -m gcs.broker CONFIG`` (:func:`run_amqtt`) with its password-file login
    plugin, which refuses a wrong password, an unknown user and a connection without a username."""

    name = "amqtt"

    def __init__(self, directory: Path, users: dict[str, str]) -> None:
        super().__init__(directory, users)
        self.describe()
        from pwdlib.hashers.argon2 import Argon2Hasher  # installed with amqtt, which uses it to check logins

        hasher = Argon2Hasher(**AMQTT_HASH_COST)
        passwords = self.directory / "passwords"
        passwords.touch(mode=0o600)
        passwords.write_text("".join(f"{user}:{hasher.hash(password)}\n" for user, password in users.items()))
        self.config = self.directory / "amqtt.yaml"
        self.config.write_text(yaml.safe_dump({
            "listeners": {"default": {"type": "tcp", "bind": f"127.0.0.1:{self.port}"}},
            "plugins": {"amqtt.plugins.authentication.FileAuthPlugin": {"password_file": str(passwords)}},
        }))

    @classmethod
    def describe(cls) -> str:
        if importlib.util.find_spec("amqtt") is None:
            raise BrokerMissing("amqtt is not installed: pip install amqtt (in the dev extra: pip install '.[dev]')")
        return f"amqtt {importlib.metadata.version('amqtt')} ({sys.executable} -m gcs.broker)"

    def command(self) -> list[str]:
        return [sys.executable, "-m", "gcs.broker", str(self.config)]


BROKERS: dict[str, type[LocalBroker]] = {"mosquitto": Mosquitto, "amqtt": Amqtt}
"""In order of preference: mosquitto is what a field station runs."""


def broker_class() -> type[LocalBroker]:
    """The broker ``DRONESHOW_BROKER`` names, else the first of :data:`BROKERS` installed;
    :class:`BrokerMissing` (naming how to install it) if that one or every one is absent."""
    wanted = os.environ.get(BROKER_ENV)
    if wanted:
        if wanted not in BROKERS:
            raise InputError(f"{BROKER_ENV}: expected one of {', '.join(BROKERS)}, got {wanted!r}")
        BROKERS[wanted].describe()
        return BROKERS[wanted]
    missing = []
    for kind in BROKERS.values():
        try:
            kind.describe()
        except BrokerMissing as error:
            missing.append(str(error))
        else:
            return kind
    raise BrokerMissing("no MQTT broker: " + "; ".join(missing))


def local_broker(directory: Path, users: dict[str, str]) -> LocalBroker:
    """The chosen broker (:func:`broker_class`), configured in ``directory`` and not started yet."""
    return broker_class()(directory, users)


def run_amqtt(config: Path) -> None:
    """Run amqtt with the YAML ``config`` until the process is terminated, sending retained messages
    as MQTT says: amqtt 0.12 also sends, at every connection, the retained messages matching any
    client's subscription (at QoS 0, so a station would hear a proposal twice, or one for a topic it
    never subscribed to); here a client gets them only for its own subscriptions (MQTT-3.3.1-6)."""
    import asyncio
    import logging

    from amqtt.broker import Broker

    class SubscribersOnlyBroker(Broker):
        async def _publish_retained_messages_for_subscription(self, subscription, session) -> None:
            subscribers = self._subscriptions.get(subscription[0], ())
            if any(s.client_id == session.client_id for s, _ in subscribers):
                await super()._publish_retained_messages_for_subscription(subscription, session)

    async def serve() -> None:
        broker = SubscribersOnlyBroker(yaml.safe_load(Path(config).read_text()))
        await broker.start()
        await asyncio.Event().wait()  # until SIGTERM from LocalBroker.stop()

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    logging.getLogger("transitions").setLevel(logging.WARNING)
    asyncio.run(serve())


if __name__ == "__main__":
    run_amqtt(Path(sys.argv[1]))
