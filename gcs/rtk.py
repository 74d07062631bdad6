"""RTK forwarding: RTCM3 from a file, TCP, serial or NTRIP source, CRC-checked, sent fleet-wide.

Frames are split and CRC-24Q checked by :class:`fleet.mavlink.rtcm.RtcmStreamParser` (pyrtcm's
CRC), then carried as fragmented GPS_RTCM_DATA (:class:`fleet.mavlink.rtcm.RtcmFragmenter`) to
every drone. Sources are async iterators of byte chunks:

- ``file:PATH`` replays a capture, once per ``period_s`` (in a loop for rehearsals);
- ``tcp:HOST:PORT`` reads a raw RTCM3 TCP stream;
- ``serial:DEVICE[@BAUD]`` reads a base receiver on a serial port (pyserial);
- ``ntrip://USER:PASSWORD@HOST[:PORT]/MOUNTPOINT`` reads an NTRIP caster (pygnssutils).
"""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.rtcm import RtcmFragmenter, RtcmStreamParser
from planner.errors import InputError

log = logging.getLogger("droneshow.rtk")

READ_TIMEOUT_S = 10.0
"""A live source silent this long is reconnected (at most ``RECONNECTS`` times in a row)."""
RECONNECTS = 5
THREAD_POLL_S = 0.5
"""How often a thread-backed source (serial, NTRIP) checks that its worker is still alive."""


class RtkSourceError(InputError):
    """A bad RTK source specification."""


async def file_source(path: Path, period_s: float = 1.0, loop: bool = True, pieces: int = 20) -> AsyncIterator[bytes]:
    """The bytes of a capture file spread over ``period_s`` seconds in ``pieces`` chunks (forever when ``loop``).

    Spreading matters: every frame becomes one datagram per drone, so a whole capture at once would
    reach a 500-drone fleet as a burst of ~20,000 datagrams, as no real base station sends.
    """
    data = Path(path).read_bytes()
    size = -(-len(data) // pieces)
    while True:
        for offset in range(0, len(data), size):
            yield data[offset : offset + size]
            if loop or offset + size < len(data):
                await asyncio.sleep(period_s / pieces)
        if not loop:
            return


async def tcp_source(host: str, port: int) -> AsyncIterator[bytes]:
    """A raw RTCM3 TCP stream; reconnects after silence or a drop, a bounded number of times in a row."""
    failures = 0
    while failures <= RECONNECTS:
        try:
            async with asyncio.timeout(READ_TIMEOUT_S):
                reader, writer = await asyncio.open_connection(host, port)
        except (OSError, TimeoutError):
            failures += 1
            await asyncio.sleep(min(2.0**failures, 10.0))
            continue
        try:
            while True:
                async with asyncio.timeout(READ_TIMEOUT_S):  # not wait_for: on 3.11 it can swallow a cancel
                    chunk = await reader.read(4096)
                if not chunk:
                    break
                failures = 0
                yield chunk
        except (OSError, TimeoutError):
            pass
        finally:
            writer.close()
        failures += 1
        await asyncio.sleep(min(2.0**failures, 10.0))  # the caster hung up: back off before reconnecting
    raise ConnectionError(f"RTK source tcp:{host}:{port}: gave up after {RECONNECTS} reconnects")


async def _thread_source(produce, describe: str) -> AsyncIterator[bytes]:
    """Bytes that ``produce(out_queue, stop_event)`` puts on a queue from a worker thread."""
    out: queue.Queue = queue.Queue()
    stop = threading.Event()
    worker = threading.Thread(target=produce, args=(out, stop), name=describe, daemon=True)
    worker.start()
    try:
        while True:
            try:
                item = await asyncio.to_thread(out.get, True, THREAD_POLL_S)
            except queue.Empty:
                if not worker.is_alive():
                    raise ConnectionError(f"RTK source {describe}: stopped") from None
                continue
            yield item[0] if isinstance(item, tuple) else item
    finally:
        stop.set()


def serial_source(device: str, baud: int = 115200) -> AsyncIterator[bytes]:
    """A base receiver's RTCM3 output on a serial port."""

    def produce(out: queue.Queue, stop: threading.Event) -> None:
        import serial

        with serial.Serial(device, baud, timeout=1.0) as port:
            while not stop.is_set():
                try:
                    chunk = port.read(4096)
                except serial.SerialException as exc:  # unplugged: the source ends (the forwarder reports it)
                    log.warning("[rtk] serial:%s: %s", device, exc)
                    return
                if chunk:
                    out.put(chunk)

    return _thread_source(produce, f"serial:{device}@{baud}")


def ntrip_source(host: str, port: int, mountpoint: str, user: str, password: str) -> AsyncIterator[bytes]:
    """An NTRIP caster's mountpoint through pygnssutils' GNSSNTRIPClient."""

    def produce(out: queue.Queue, stop: threading.Event) -> None:
        from pygnssutils import GNSSNTRIPClient

        client = GNSSNTRIPClient()
        client.run(
            server=host, port=port, mountpoint=mountpoint, ntripuser=user, ntrippassword=password,
            datatype="RTCM", output=out, stopevent=stop,
        )
        stop.wait()
        client.stop()

    return _thread_source(produce, f"ntrip://{host}:{port}/{mountpoint}")


def open_source(spec: str, loop: bool = True, file_period_s: float = 1.0) -> AsyncIterator[bytes]:
    """The source that ``spec`` names (see the module docstring); RtkSourceError if it is malformed.
    A capture file is replayed once per ``file_period_s``."""
    kind, _, rest = spec.partition(":")
    if kind == "file" and rest:
        path = Path(rest)
        if not path.is_file():
            raise RtkSourceError(f"RTK source {spec!r}: no such file")
        return file_source(path, period_s=file_period_s, loop=loop)
    if kind == "tcp":
        host, _, port = rest.rpartition(":")
        if host and port.isdigit():
            return tcp_source(host, int(port))
    if kind == "serial" and rest:
        device, _, baud = rest.partition("@")
        if not baud or baud.isdigit():
            return serial_source(device, int(baud or 115200))
    if kind == "ntrip":
        url = urlsplit(spec)
        if url.hostname and url.path.strip("/"):
            return ntrip_source(url.hostname, url.port or 2101, url.path.strip("/"), url.username or "anon", url.password or "")
    raise RtkSourceError(
        f"RTK source {spec!r}: expected file:PATH, tcp:HOST:PORT, serial:DEVICE[@BAUD] or ntrip://USER:PASS@HOST[:PORT]/MOUNT"
    )


@dataclass
class RtkStats:
    frames: int = 0
    bad_frames: int = 0
    bytes: int = 0
    messages: int = 0
    oversize_frames: int = 0
    started_s: float = 0.0
    last_sent_s: float | None = None
    longest_gap_s: float = 0.0
    """The longest time (s, station monotonic) between two frames sent: a stalled source or event loop."""

    def sent(self, now_s: float) -> None:
        """Note a frame sent at ``now_s``."""
        if self.last_sent_s is not None:
            self.longest_gap_s = max(self.longest_gap_s, now_s - self.last_sent_s)
        self.last_sent_s = now_s

    def line(self, now_s: float) -> str:
        elapsed = max(now_s - self.started_s, 1e-9)
        return (
            f"RTK: {self.frames} frames ({self.frames / elapsed:.1f}/s), {self.bytes / elapsed:.0f} B/s, "
            f"{self.messages} GPS_RTCM_DATA sent, longest gap {self.longest_gap_s:.1f} s, {self.bad_frames} bad CRC, "
            f"{self.oversize_frames} oversize"
        )


class RtkForwarder:
    """Reads ``source`` and sends every valid RTCM3 frame to the whole fleet over ``link``;
    logs its rates every ``report_every_s`` seconds."""

    def __init__(
        self, link: MavlinkLink, source: AsyncIterator[bytes], report_every_s: float = 15.0, types: set[int] | None = None,
        copies: int = 1,
    ) -> None:  # fmt: skip
        """``types``: forward only these RTCM3 message types (None: all), to save link bandwidth.

        ``copies``: how many times each GPS_RTCM_DATA goes out. GPS_RTCM_DATA is never acknowledged,
        so on a lossy link a second copy is what keeps corrections flowing: at 20 % loss a frame of
        one fragment is lost with p = 0.2 once and p = 0.04 twice. Measured on 100 simulated drones
        with 1 % of bytes corrupted (40 % of datagrams): 34 lost RTK fixed within 60 s with one copy,
        none with two; it costs 2-7 % of a core more at 300 drones. The drone's reassembler drops an
        exact duplicate fragment; ArduPilot does too, and with its RTCM decoding on
        (``GPS_DRV_OPTIONS``) it also drops a duplicate whole frame.
        """
        if copies < 1:
            raise ValueError(f"copies must be at least 1, got {copies}")
        self.link = link
        self.source = source
        self.types = types
        self.copies = copies
        self.parser = RtcmStreamParser()
        self.fragmenter = RtcmFragmenter()
        self.stats = RtkStats()
        self.report_every_s = report_every_s

    async def run(self) -> None:
        """Forward until the source ends (or the task is cancelled)."""
        self.stats.started_s = last_report_s = time.monotonic()
        async for chunk in self.source:
            for frame in self.parser.feed(chunk):
                if self.types is not None and frame.message_type not in self.types:
                    continue
                for message in self.fragmenter.messages(frame.raw):
                    for _ in range(self.copies):
                        self.link.send_fleet(message)
                    self.stats.messages += self.copies
                self.stats.frames += 1
                self.stats.bytes += len(frame.raw)
                self.stats.sent(time.monotonic())
            self.stats.bad_frames = self.parser.bad_frames
            self.stats.oversize_frames = self.fragmenter.oversize_frames
            now_s = time.monotonic()
            if now_s - last_report_s >= self.report_every_s:
                last_report_s = now_s
                log.info("[rtk] %s", self.stats.line(now_s))
