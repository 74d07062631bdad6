"""The minimum-delay clock estimate: delays do not move it, a clock jumping ahead shows at once, a reboot restarts it."""

from __future__ import annotations

import numpy as np

from fleet.gnss_clock import CLOCK_WINDOW_S, GnssClockEstimate

TRUE_OFFSET_S = 1_700_000_000.0  # the drone's UNIX time minus the station's monotonic time
BOOTED_AT_S = 5.0  # station monotonic time of the drone's boot


def feed(clock: GnssClockEstimate, sent_s: np.ndarray, delays_s: np.ndarray, offset_s: float = TRUE_OFFSET_S,
         booted_at_s: float = BOOTED_AT_S) -> None:
    """SYSTEM_TIMEs made on board at station times ``sent_s``, each arriving ``delays_s`` later."""
    for sent, delay in zip(sent_s, delays_s):
        clock.add(sent + offset_s, sent - booted_at_s, sent + delay)


def test_the_estimate_is_the_least_delayed_sample_so_jitter_does_not_move_it():
    rng = np.random.default_rng(1)
    clock = GnssClockEstimate()
    sent = np.arange(100.0, 130.0, 1.0)
    delays = 0.06 + 0.1 * rng.random(sent.size)
    feed(clock, sent, delays)
    assert abs(clock.offset_s - (TRUE_OFFSET_S - delays.min())) < 1e-6
    late = GnssClockEstimate()
    one_in_three = np.arange(sent.size) % 3 == 1
    feed(late, sent, delays + np.where(one_in_three, 1.0, 0.0))  # a second late, as behind a stalled queue
    assert abs(late.offset_s - (TRUE_OFFSET_S - delays[~one_in_three].min())) < 1e-6
    assert abs(late.boot_instant_s - (BOOTED_AT_S + delays[~one_in_three].min())) < 1e-6


def test_samples_older_than_the_window_are_forgotten():
    clock = GnssClockEstimate()
    feed(clock, np.array([10.0]), np.array([0.01]))  # the least delayed, but too old once the next arrive
    feed(clock, np.arange(11.0, 11.0 + CLOCK_WINDOW_S + 5.0), np.full(int(CLOCK_WINDOW_S) + 5, 0.1))
    assert abs(clock.offset_s - (TRUE_OFFSET_S - 0.1)) < 1e-6


def test_a_clock_jumping_ahead_shows_in_the_next_sample():
    clock = GnssClockEstimate()
    feed(clock, np.arange(10.0, 30.0), np.full(20, 0.06))
    feed(clock, np.array([30.0]), np.array([0.15]), offset_s=TRUE_OFFSET_S + 0.2)  # 200 ms ahead from now on
    assert abs(clock.offset_s - (TRUE_OFFSET_S + 0.2 - 0.15)) < 1e-6


def test_a_reboot_restarts_the_estimate_and_no_gnss_time_leaves_only_the_boot_instant():
    clock = GnssClockEstimate()
    feed(clock, np.arange(20.0, 30.0), np.full(10, 0.06))
    feed(clock, np.array([34.0]), np.array([0.5]), booted_at_s=32.0)  # rebooted at 32 s, its first sample late
    assert abs(clock.boot_instant_s - 32.5) < 1e-6
    assert len(clock.samples) == 1
    clock.add(0.0, 3.0, 35.1)
    assert clock.offset_s is None and abs(clock.boot_instant_s - 32.1) < 1e-6
