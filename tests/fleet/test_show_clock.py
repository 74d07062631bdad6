"""The show clock both sides compute under pauses (fleet.show_clock), and its command on the wire."""

import math

import numpy as np
import pytest

from fleet.mavlink import commands
from fleet.mavlink.codec import MavCodec
from fleet.mavlink.commands import CommandRequest, MavCmd
from fleet.show_clock import PAUSE_RAMP_S, ShowClock

STEP_S = 1e-3


def paused_at(at_s: float) -> ShowClock:
    clock = ShowClock()
    assert clock.change_rate(at_s, 0.0)
    return clock


def numeric_rates(clock: ShowClock, elapsed_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d(tau)/dt and d2tau/dt2 by finite differences of show_time alone."""
    tau = clock.show_time(elapsed_s)
    rate = np.gradient(tau, elapsed_s)
    return rate, np.gradient(rate, elapsed_s)


def test_a_pause_runs_at_rate_one_until_its_instant_then_comes_to_rest_half_a_ramp_later():
    clock = paused_at(10.0)
    assert float(clock.show_time(7.5)) == 7.5 and not clock.paused(9.99)
    assert clock.paused(10.0) and clock.rate(10.0) == (1.0, 0.0)
    # at rest: the integral of a half-cosine from 1 to 0 over the ramp is half of it
    assert float(clock.show_time(10.0 + PAUSE_RAMP_S)) == pytest.approx(10.0 + PAUSE_RAMP_S / 2, abs=1e-12)
    assert float(clock.show_time(100.0)) == pytest.approx(10.0 + PAUSE_RAMP_S / 2, abs=1e-12)
    assert clock.rate(10.0 + PAUSE_RAMP_S) == (0.0, 0.0)


def test_the_rates_are_the_derivatives_of_show_time_and_continuous():
    clock = paused_at(10.0)
    clock.change_rate(16.0, 1.0)
    clock.change_rate(18.0, 0.0)  # a pause during the continue's ramp starts from the rate reached
    t = np.arange(8.0, 26.0, STEP_S)
    rate, rate_change = numeric_rates(clock, t)
    given = np.array([clock.rate(float(v)) for v in t])
    smooth = np.ones(t.size, dtype=bool)  # away from the ends and from 18 s, where the rate's slope steps
    smooth[:2] = smooth[-2:] = False
    smooth[np.abs(t - 18.0) < 3 * STEP_S] = False
    assert np.abs(given[smooth, 0] - rate[smooth]).max() < 1e-5
    assert np.abs(given[smooth, 1] - rate_change[smooth]).max() < 1e-3
    assert np.abs(np.diff(given[:, 0])).max() < 1e-3  # no step in the rate, even where the pause cut the continue


def test_the_ramp_keeps_a_plan_at_3_m_s_and_3_m_s2_within_3_25_m_s2():
    # |a| <= |p''| rate^2 + |p'| |rate'| with |p'| <= 3 m/s and |p''| <= 3 m/s^2, the worst case aligned
    t = np.arange(9.0, 10.0 + PAUSE_RAMP_S + 1.0, STEP_S)
    rate, rate_change = numeric_rates(paused_at(10.0), t)
    worst_mps2 = 3.0 * rate**2 + 3.0 * np.abs(rate_change)
    assert 3.2 < worst_mps2[2:-2].max() < 3.25
    assert rate.max() <= 1.0 + 1e-9  # speed only falls


def test_repeated_and_stale_commands_change_nothing():
    clock = paused_at(10.0)
    assert not clock.change_rate(12.0, 0.0)  # already pausing: a copy, or the operator's hold on top
    assert clock.change_rate(20.0, 1.0)
    assert not clock.change_rate(10.0, 0.0)  # a late copy of the first pause, after the continue
    assert len(clock.ramps) == 2 and clock.target_rate == 1.0
    with pytest.raises(ValueError):
        clock.change_rate(30.0, 0.5)


def test_the_delay_counts_continued_pauses_only():
    clock = paused_at(10.0)
    assert clock.delay_s() == 0.0  # paused, maybe for good
    clock.change_rate(20.0, 1.0)
    # tau 12 at rest from 14 s, continuing adds half a ramp: tau 14 at 24 s, so the show runs 10 s late
    assert clock.delay_s() == pytest.approx(20.0 - 10.0, abs=1e-12)
    assert float(clock.show_time(30.0)) == pytest.approx(30.0 - 10.0, abs=1e-12)


def test_the_pause_command_carries_its_instant_to_a_quarter_millisecond_within_an_hour():
    at_s = 3599.123456
    frame = MavCodec(255, 190).encode(commands.pause_continue(7, 1, False, at_s))
    [received] = MavCodec(1, 1).parse_datagram(frame)
    request = CommandRequest.from_message(received)
    assert request.command == MavCmd.DO_PAUSE_CONTINUE == 193
    assert request.params[0] == 0.0 and abs(request.params[1] - at_s) < 2.5e-4
    assert CommandRequest.from_message(MavCodec(1, 1).parse_datagram(
        MavCodec(255, 190).encode(commands.pause_continue(7, 1, True, math.nan)))[0]).params[0] == 1.0
