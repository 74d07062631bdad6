"""A drone's GNSS clock as the station sees it: its offset from the station's monotonic clock,
estimated from SYSTEM_TIME samples so that link latency and jitter do not move it.

Each sample gives ``time_unix_usec − arrival`` (station monotonic): the true offset minus that
datagram's delay (radio, queues, retransmission, the station's own event loop). Delays only ever
make a sample arrive late, so the largest sample of a window is the one with the least delay and
the closest to the true offset: NTP's minimum-delay filter (RFC 5905, section 10). Over a window
of tens of samples that minimum is close to the link's latency floor, the same for every drone on
the same link, so drones compare with one another within a few ms even at 60-160 ms latency.

A sample's ``time_unix_usec − time_boot_ms`` is the drone's boot instant in its own GNSS time,
measured on board without any link delay: it stays put while the drone's clock runs true, and
moves at once when its GNSS time steps or the drone reboots. Such a step restarts the window, so a
clock that goes wrong is judged from its new samples only, never hidden behind older ones.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

CLOCK_WINDOW_S = 60.0
"""Samples that arrived within this long before the newest one form the estimate. At 1 Hz and 30 %
loss that is about 40 samples; the station's clock drifts from GNSS time by < 50 ppm, 3 ms over it."""
CLOCK_SAMPLES = 128
"""At most this many samples are kept (SYSTEM_TIME may be streamed or requested faster than 1 Hz)."""
CLOCK_STEP_S = 0.02
"""A change of the drone's boot instant in its own GNSS time larger than this (its clock stepped, or
it rebooted) restarts the estimate. Milliseconds of ``time_boot_ms`` and on-board jitter stay below."""


class ClockSample(NamedTuple):
    """One SYSTEM_TIME: its arrival (station monotonic s), ``offset_s`` (drone UNIX time − arrival)
    and ``boot_unix_s`` (drone UNIX time − time since boot: the boot instant in the drone's GNSS time)."""

    received_s: float
    offset_s: float
    boot_unix_s: float


@dataclass(slots=True)
class GnssClockEstimate:
    """The minimum-delay estimate of one drone's GNSS time against the station's monotonic clock."""

    samples: deque[ClockSample] = field(default_factory=lambda: deque(maxlen=CLOCK_SAMPLES))

    def add(self, unix_s: float, boot_s: float, received_s: float) -> None:
        """One SYSTEM_TIME: the drone's GNSS UNIX time and time since boot (s), arrived at ``received_s``.
        A UNIX time of 0 (the drone has no GNSS time now) leaves no estimate."""
        if not unix_s:
            self.samples.clear()
            return
        sample = ClockSample(received_s, unix_s - received_s, unix_s - boot_s)
        if self.samples and abs(sample.boot_unix_s - self.samples[-1].boot_unix_s) > CLOCK_STEP_S:
            self.samples.clear()
        self.samples.append(sample)
        while received_s - self.samples[0].received_s > CLOCK_WINDOW_S:
            self.samples.popleft()

    @property
    def offset_s(self) -> float | None:
        """The drone's UNIX time minus station monotonic time (s), or None before any sample."""
        return max(s.offset_s for s in self.samples) if self.samples else None

    @property
    def boot_instant_s(self) -> float | None:
        """Station monotonic time (s) at which the drone booted, from the same minimum-delay sample
        (a late SYSTEM_TIME does not move it; a reboot does), or None before any sample."""
        return self.samples[-1].boot_unix_s - self.offset_s if self.samples else None
