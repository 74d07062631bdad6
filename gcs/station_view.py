"""The station's view model: what the dashboard, the MQTT bridge and the flight recorder look at and may do.

A :class:`StationView` is the fleet record, callables for the show phase and the GPS start time, and a stream
of :class:`Event` s (alerts, workflow lines, operator commands) fed by :class:`EventTap` from the ``droneshow``
loggers. An :class:`OperatorActions` is what an operator may do: abort, land all, return all, hold all (a
synchronised pause of the show), continue all, land one slot.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field

from fleet import gpstime
from fleet.state import DroneId, FleetState
from gcs.preflight import fleet_clock_offset_s


@dataclass(frozen=True)
class Event:
    """Something that happened at a station: ``kind`` is ``alert``, ``event`` or ``command``;
    ``source`` says who raised it (``station``, ``dashboard``, ``mqtt``, ``log``)."""

    kind: str
    text: str
    source: str = "station"
    t_unix: float = field(default_factory=time.time)


@dataclass
class StationView:
    """The live picture of one station, read by the dashboard, the MQTT bridge and the flight recorder.

    ``phase()``: the workflow phase; ``start_gps_s()``: the GPS start time once set;
    ``deviation_m()``: metres off plan per drone, when a monitor knows it; ``now_s()``: the clock of
    ``DroneState.last_seen_s`` (station monotonic); ``gps_now_s()``: fleet GNSS time, by default
    the drones' median SYSTEM_TIME carried forward (the host clock until a drone reports one).
    """

    fleet: FleetState
    phase: Callable[[], str] = lambda: "idle"
    start_gps_s: Callable[[], float | None] = lambda: None
    deviation_m: Callable[[], Mapping[DroneId, float]] = dict
    now_s: Callable[[], float] = time.monotonic
    gps_now_s: Callable[[], float] | None = None
    name: str = "show"
    label: str = ""
    """Which part of the show this station flies, when several do (e.g. ``station A, slots 1-250``)."""
    alerts: deque[Event] = field(default_factory=lambda: deque(maxlen=200))
    listeners: list[Callable[[Event], None]] = field(default_factory=list)

    def fleet_gps_now_s(self) -> float:
        if self.gps_now_s is not None:
            return self.gps_now_s()
        offset_s = fleet_clock_offset_s(list(self.fleet.values()))
        return gpstime.gps_now() if offset_s is None else float(gpstime.unix_to_gps(self.now_s() + offset_s))

    def show_time_s(self) -> float | None:
        """Seconds since the GPS start time (negative during the countdown), or None before it is set."""
        start = self.start_gps_s()
        return None if start is None else self.fleet_gps_now_s() - start

    def emit(self, kind: str, text: str, source: str = "station", t_unix: float | None = None) -> Event:
        """Record an event (that happened at ``t_unix``, default now) and hand it to every listener."""
        event = Event(kind, text, source, time.time() if t_unix is None else t_unix)
        if kind == "alert":
            self.alerts.append(event)
        for listener in list(self.listeners):
            listener(event)
        return event


class EventTap(logging.Handler):
    """Turns ``droneshow`` log records into view events: ``ALERT …`` lines (the monitor's) become alerts.

    ``logging.getLogger("droneshow").addHandler(EventTap(view))``.
    """

    def __init__(self, view: StationView, level: int = logging.INFO) -> None:
        super().__init__(level)
        self.view = view

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if text.startswith("ALERT "):
            self.view.emit("alert", text.removeprefix("ALERT "))
        else:
            self.view.emit("event", text)


@dataclass(frozen=True)
class OperatorActions:
    """What an operator may do: to the whole fleet, or (``land_slot``) to the drone of one show slot.
    Each callable may return an awaitable; an action that is None is not offered (e.g. to MQTT clients)."""

    abort: Callable[[], object]
    land_all: Callable[[], object]
    return_all: Callable[[], object]
    hold_all: Callable[[], object] | None = None
    land_slot: Callable[[int], object] | None = None
    continue_all: Callable[[], object] | None = None

    @classmethod
    def to_queue(cls, operator: asyncio.Queue[str]) -> OperatorActions:
        """Actions that put the workflow's operator lines (``abort``, ``land``, ``return``, ``hold``,
        ``continue``, ``land SLOT``) on its queue."""
        return cls(
            abort=lambda: operator.put_nowait("abort"),
            land_all=lambda: operator.put_nowait("land"),
            return_all=lambda: operator.put_nowait("return"),
            hold_all=lambda: operator.put_nowait("hold"),
            land_slot=lambda slot: operator.put_nowait(f"land {slot}"),
            continue_all=lambda: operator.put_nowait("continue"),
        )

    def available(self, name: str) -> bool:
        """Whether the action called ``name`` (as for :meth:`invoke`) is offered."""
        return {"hold": self.hold_all, "continue": self.continue_all, "land slot": self.land_slot}.get(name, True) is not None

    def invoke(self, name: str, slot: int | None = None) -> None:
        """Run the action called ``name`` (``abort``, ``land``, ``return``, ``hold``, ``continue``, or
        ``land slot`` with ``slot``); awaitables become tasks."""
        if name == "land slot":
            outcome = self.land_slot(slot)
        else:
            whole_fleet = {"abort": self.abort, "land": self.land_all, "return": self.return_all, "hold": self.hold_all,
                           "continue": self.continue_all}
            outcome = whole_fleet[name]()
        if isinstance(outcome, Awaitable):
            asyncio.ensure_future(outcome)
