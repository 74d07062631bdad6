"""gcs.landing: who stays paused when some drones did not get their landing file, and the instant sent."""

import numpy as np

from gcs.landing import staying_slots


def straight(start, end, steps=50):
    return np.linspace(start, end, steps)


def test_a_drone_whose_landing_passes_one_that_stays_stays_too_and_so_on():
    tracks = np.stack([
        straight((0.0, 0.0, 10.0), (0.0, 0.0, 0.0)),  # 0: no file, stays at (0, 0, 10)
        straight((10.0, 0.0, 10.0), (-10.0, 1.0, 10.0)),  # 1: flies 1 m past drone 0
        straight((20.0, 0.0, 10.0), (20.0, 0.0, 0.0)),  # 2: far from everyone
        straight((-10.0, 5.0, 10.0), (10.0, 5.0, 10.0)),  # 3: passes 5 m from drone 0 and from drone 1: flies
        straight((30.0, 0.0, 10.0), (11.0, 0.0, 10.0)),  # 4: ends 1 m from where drone 1 stays
    ], axis=1)
    staying = staying_slots(tracks, np.arange(5), np.array([0]), clearance_m=2.75)
    assert staying == {0, 1, 4}


def test_everyone_delivered_nobody_stays():
    tracks = np.stack([straight((0.0, 0.0, 10.0), (0.0, 0.0, 0.0)), straight((3.0, 0.0, 10.0), (3.0, 0.0, 0.0))], axis=1)
    assert staying_slots(tracks, np.arange(2), np.array([], dtype=np.int64), clearance_m=2.75) == set()


def test_an_activation_instant_rounds_up_to_a_float32_never_before_the_rest():
    from gcs.landing import float32_not_before

    for value in (10.896999979019165, 7.5, 1e-3, 1234.56789):
        sent = float32_not_before(value)
        assert sent >= value and float(np.float32(sent)) == sent and sent - value < 1e-3
    assert float32_not_before(7.5) == 7.5  # exact in float32: unchanged
