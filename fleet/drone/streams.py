"""When each drone of a fleet sends each telemetry stream: one (n, streams) array of deadlines.

Rates are set per drone with SET_MESSAGE_INTERVAL. The fleet polls the deadlines every 10 ms,
so a stream faster than 100 Hz is capped at one message per poll.
"""

from __future__ import annotations

import math

import numpy as np

from fleet.mavlink.codec import mavlink2

STREAM_IDS: tuple[int, ...] = (
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,
)

DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
    mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}

class StreamScheduler:
    """Deadlines (loop seconds) of every stream of n drones; ``inf`` interval means disabled.

    ``stream_ids`` are the streams it schedules (default ``STREAM_IDS``); each needs a rate in
    ``DEFAULT_RATES_HZ`` or ``rates_hz``."""

    def __init__(
        self, n: int, now_s: float, rates_hz: dict[int, float] | None = None, seed: int = 0, stream_ids: tuple[int, ...] = STREAM_IDS
    ) -> None:  # fmt: skip
        rates = {**DEFAULT_RATES_HZ, **(rates_hz or {})}
        self.stream_ids = stream_ids
        self._column = {msg_id: i for i, msg_id in enumerate(stream_ids)}
        self.default_interval_s = np.array([_interval(rates[m]) for m in stream_ids])
        self.interval_s = np.tile(self.default_interval_s, (n, 1))
        # spread the first deadlines over one interval so that n drones do not send in one burst
        phase = np.random.default_rng(seed).random((n, len(stream_ids)))
        self.next_due_s = now_s + phase * np.where(np.isfinite(self.interval_s), self.interval_s, 1.0)

    def set_interval(self, drone: int, msg_id: int, interval_us: float, now_s: float) -> bool:
        """Apply SET_MESSAGE_INTERVAL semantics (-1 disable, 0 default, else microseconds); False if unknown."""
        column = self._column.get(msg_id)
        if column is None:
            return False
        if interval_us < 0:
            interval = math.inf
        elif interval_us == 0:
            interval = self.default_interval_s[column]
        else:
            interval = interval_us * 1e-6
        self.interval_s[drone, column] = interval
        self.next_due_s[drone, column] = now_s + (interval if math.isfinite(interval) else 0.0)
        return True

    def interval_us(self, drone: int, msg_id: int) -> int:
        """MESSAGE_INTERVAL's interval_us for ``drone``'s stream ``msg_id``: -1 disabled, 0 not available, else microseconds."""
        column = self._column.get(msg_id)
        if column is None:
            return 0
        interval = float(self.interval_s[drone, column])
        return -1 if not math.isfinite(interval) else max(1, round(interval * 1e6))

    def reset(self, drone: int, first_due_s: float) -> None:
        """Default rates for ``drone`` again (as after a reboot), nothing due before ``first_due_s``."""
        self.interval_s[drone] = self.default_interval_s
        self.next_due_s[drone] = first_due_s

    def pop_due(self, now_s: float, alive: np.ndarray) -> list[tuple[int, int]]:
        """(drone, msg_id) pairs due at ``now_s`` among ``alive`` (n,) drones; their deadlines move on."""
        due = (self.next_due_s <= now_s) & alive[:, None]
        rows, cols = np.nonzero(due)
        if rows.size:
            advanced = self.next_due_s[rows, cols] + self.interval_s[rows, cols]
            # a drone that fell more than one interval behind restarts from now instead of bursting
            self.next_due_s[rows, cols] = np.where(advanced < now_s, now_s + self.interval_s[rows, cols], advanced)
        return [(int(r), self.stream_ids[c]) for r, c in zip(rows, cols)]


def _interval(rate_hz: float) -> float:
    return math.inf if rate_hz <= 0 else 1.0 / rate_hz
