"""A drone's clocks as the station sees them, from its SYSTEM_TIMEs: when it booted and how far its
GNSS time is from the station's monotonic clock, estimated so that link latency and jitter do not
move them.

A SYSTEM_TIME's GNSS UNIX time minus its arrival (station monotonic) is the clock offset minus that
datagram's delay (radio, queues, retransmission, a busy event loop at either end); its arrival minus
its time since boot is the drone's boot instant on the station's clock plus that delay. Delays only
make a sample late, so the largest offset and the smallest boot instant over a window are those of
the least delayed samples: NTP's minimum-delay filter (RFC 5905, section 10). Over a window of tens
of samples that is within a few ms of the link's latency floor, the same for every drone on the same
link, so drones compare within a few ms even at 60-160 ms latency. A reboot (time since boot going
back) restarts the window. A clock that jumps ahead shows at once; one that falls behind, once the
samples from before have left the window.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

CLOCK_WINDOW_S = 60.0
"""Samples that arrived within this long before the newest one form the estimate. At 1 Hz and 30 %
loss that is about 40 samples; the drone's and the station's clocks drift apart by < 50 ppm, 3 ms over it."""
CLOCK_SAMPLES = 128
"""At most this many samples are kept (SYSTEM_TIME may be streamed or requested faster than 1 Hz)."""
REBOOT_BACK_S = 1.5
"""Time since boot going back by more than this is a reboot (a datagram reordered behind a later one
is older by well under a second)."""


class ClockSample(NamedTuple):
    """One SYSTEM_TIME: its arrival (station monotonic s), the drone's time since boot (s) and its
    GNSS UNIX time (s, 0 without GNSS time)."""

    received_s: float
    boot_s: float
    unix_s: float


@dataclass(slots=True)
class GnssClockEstimate:
    """The minimum-delay estimate of one drone's boot instant and GNSS clock against the station's clock."""

    samples: deque[ClockSample] = field(default_factory=lambda: deque(maxlen=CLOCK_SAMPLES))
    newest: ClockSample | None = None
    """The sample with the latest time since boot (a reordered datagram is older)."""

    def add(self, unix_s: float, boot_s: float, received_s: float) -> None:
        """One SYSTEM_TIME: the drone's GNSS UNIX time (0: none) and time since boot (s), arrived at ``received_s``."""
        sample = ClockSample(received_s, boot_s, unix_s)
        if self.newest is not None and boot_s < self.newest.boot_s - REBOOT_BACK_S:
            self.samples.clear()
            self.newest = None
        if self.newest is None or boot_s >= self.newest.boot_s:
            self.newest = sample
        self.samples.append(sample)
        while received_s - self.samples[0].received_s > CLOCK_WINDOW_S:
            self.samples.popleft()

    @property
    def boot_instant_s(self) -> float | None:
        """Station monotonic time (s) at which the drone booted, or None before any sample."""
        return min(s.received_s - s.boot_s for s in self.samples) if self.samples else None

    @property
    def gnss_minus_boot_s(self) -> float | None:
        """The drone's GNSS UNIX time minus its time since boot (s), as its SYSTEM_TIMEs state them (no
        delay involved; the smallest, as a time since boot in whole ms falls short by under 1 ms), or None
        while none carried GNSS time."""
        return min((s.unix_s - s.boot_s for s in self.samples if s.unix_s), default=None)

    @property
    def offset_s(self) -> float | None:
        """The drone's GNSS UNIX time minus station monotonic time (s), or None while it has no GNSS time."""
        if self.newest is None or not self.newest.unix_s:
            return None
        return max(s.unix_s - s.received_s for s in self.samples if s.unix_s)
