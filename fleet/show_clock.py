"""Show time under synchronised pauses: how the drones and the station agree where in its
trajectory every drone is.

A drone flies its trajectory at show time tau. Without a pause tau is the elapsed time since the
GPS start time. A pause (``DO_PAUSE_CONTINUE`` param1 0, ``fleet.mavlink.commands.pause_continue``)
ramps the rate d(tau)/dt from 1 to 0 over :data:`PAUSE_RAMP_S`, a continue ramps it back to 1; each
ramp begins at an elapsed time the station chose. Every drone that applies the same ramps at the
same elapsed time stays on its own planned path, and at every instant all of them are at the
plan's positions of one common tau, so the separation the planner verified holds throughout.

The ramp is a half cosine, rate(u) = r0 + (r1 - r0) (1 - cos(pi u / T)) / 2 for u in [0, T]: d2tau/dt2
is 0 at both ends, so the commanded acceleration has no step. The flown acceleration is
a = p''(tau) rate^2 + p'(tau) d(rate)/dt. With the plan's limits |p'| <= 3 m/s and |p''| <= 3 m/s^2 its
worst case (the plan braking at full speed, both terms aligned) is 3 max(rate^2 + |d(rate)/dt|):
3.23 m/s^2 for T = 4 s (3 s: 3.40, 2 s: 3.86, 6 s: 3.10), so 4 s keeps within ~8 % of the plan's limit
(the simulated airframe allows 6 m/s^2); speed only falls. A pause lets tau run T/2 = 2 s on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PAUSE_RAMP_S = 4.0
"""Length of every pause or continue ramp (s); see the module docstring for why 4 s."""
PAUSE_SHOW_TIME_S = PAUSE_RAMP_S / 2
"""Show time a pause ramp from rate 1 covers until the show rests (the half cosine's mean rate is 1/2)."""


@dataclass(frozen=True)
class RateRamp:
    """d(tau)/dt going from ``from_rate`` to ``to_rate`` over PAUSE_RAMP_S from elapsed time ``start_s``
    (seconds since the GPS start time), where show time is ``show_time_s``."""

    start_s: float
    show_time_s: float
    from_rate: float
    to_rate: float

    def show_time(self, elapsed_s: np.ndarray | float) -> np.ndarray:
        """tau (s) at ``elapsed_s`` >= ``start_s``, this ramp and then its end rate continuing."""
        since = np.asarray(elapsed_s, dtype=np.float64) - self.start_s
        u = np.clip(since, 0.0, PAUSE_RAMP_S)
        change = self.to_rate - self.from_rate
        ramped = u / 2 - PAUSE_RAMP_S / (2 * math.pi) * np.sin(math.pi * u / PAUSE_RAMP_S)
        return self.show_time_s + self.from_rate * u + change * ramped + self.to_rate * np.maximum(since - PAUSE_RAMP_S, 0.0)

    def rate(self, elapsed_s: float) -> tuple[float, float]:
        """(d(tau)/dt, d2tau/dt2 in 1/s) at ``elapsed_s`` >= ``start_s``."""
        u = min(max(elapsed_s - self.start_s, 0.0), PAUSE_RAMP_S)
        change = self.to_rate - self.from_rate
        phase = math.pi * u / PAUSE_RAMP_S
        if u >= PAUSE_RAMP_S:
            return self.to_rate, 0.0
        return self.from_rate + change * (1 - math.cos(phase)) / 2, change * math.pi / (2 * PAUSE_RAMP_S) * math.sin(phase)


class ShowClock:
    """Show time as a function of elapsed time since the GPS start: rate 1, changed by pause and continue ramps."""

    def __init__(self) -> None:
        self.ramps: list[RateRamp] = []

    @property
    def target_rate(self) -> float:
        """The rate the clock goes to: 0 once a pause is commanded (even one not begun yet), else 1."""
        return self.ramps[-1].to_rate if self.ramps else 1.0

    def show_time(self, elapsed_s: np.ndarray | float) -> np.ndarray:
        """tau (s) at ``elapsed_s`` (any shape)."""
        elapsed = np.asarray(elapsed_s, dtype=np.float64)
        tau = elapsed.copy()
        for ramp in self.ramps:  # in order of start: a later ramp takes over from its start
            tau = np.where(elapsed >= ramp.start_s, ramp.show_time(elapsed), tau)
        return tau

    def rate(self, elapsed_s: float) -> tuple[float, float]:
        """(d(tau)/dt, d2tau/dt2 in 1/s) at ``elapsed_s``."""
        ramp = self._ramp_at(elapsed_s)
        return (1.0, 0.0) if ramp is None else ramp.rate(elapsed_s)

    def paused(self, elapsed_s: float) -> bool:
        """Whether a pause has begun by ``elapsed_s`` (ramping down or at rest) and no continue since."""
        ramp = self._ramp_at(elapsed_s)
        return ramp is not None and ramp.to_rate == 0.0

    def change_rate(self, at_s: float, to_rate: float) -> bool:
        """Ramp to ``to_rate`` (0 pause, 1 continue) from elapsed ``at_s``. Nothing changes (False) when
        the clock already goes to ``to_rate`` (a repeated command) or ``at_s`` is not after the last
        ramp's start (a stale copy of an older command)."""
        if to_rate not in (0.0, 1.0):
            raise ValueError(f"a show clock pauses (0) or continues (1), not rate {to_rate}")
        if to_rate == self.target_rate or (self.ramps and at_s <= self.ramps[-1].start_s):
            return False
        from_rate, _ = self.rate(at_s)
        self.ramps.append(RateRamp(at_s, float(self.show_time(at_s)), from_rate, to_rate))
        return True

    def delay_s(self) -> float:
        """How much later than planned the show ends (s) after the continues so far; a pause still in
        effect is not counted (it might never be continued)."""
        resumed = [ramp for ramp in self.ramps if ramp.to_rate == 1.0]
        if not resumed:
            return 0.0
        end_s = resumed[-1].start_s + PAUSE_RAMP_S
        return end_s - float(resumed[-1].show_time(end_s))

    def _ramp_at(self, elapsed_s: float) -> RateRamp | None:
        started = [ramp for ramp in self.ramps if ramp.start_s <= elapsed_s]
        return started[-1] if started else None
