"""The operator's live dashboard: a rich ``Live`` view of the fleet, the countdown, alerts and operator keys.

It shows a ``gcs.station_view.StationView`` and acts through its ``OperatorActions``. A drone that
``fleet.state.DroneState.lost`` judges silent is shown as LOST (glyph ``L``, counted as LOST, not in its last stage).

Keys: ``a`` abort, ``l`` land all, ``r`` return all, ``h`` hold all, ``c`` continue all, ``s`` land one drone (type its
show slot, then Enter); each is confirmed with ``y`` (any other key, or 5 s without one, cancels).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from fleet.mavlink.codec import mavlink2
from fleet.stage import ShowStage
from fleet.state import DroneState, stage_name
from gcs.station_view import OperatorActions, StationView

RTK_FIXED = mavlink2.GPS_FIX_TYPE_RTK_FIXED


# -- per-drone condition -------------------------------------------------------------------------


@dataclass(frozen=True)
class DashboardLimits:
    """When a cell turns from its stage colour to a warning (SI units)."""

    link_timeout_s: float | None = None
    """A drone silent this long is shown as LOST, not in its last stage; None: as ``DroneState.lost`` judges it."""
    battery_low_pct: float = 20.0
    bubble_m: float = 2.0


# condition -> (glyph, style, label); checked in this order, the first that holds colours the cell
CONDITIONS: dict[str, tuple[str, str, str]] = {
    "link": ("L", "bold white on red", "link lost"),
    "error": ("E", "bold white on red", "in ERROR"),
    "deviation": ("D", "bold black on dark_orange", "off plan"),
    "rtk": ("R", "bold black on yellow", "RTK not fixed"),
    "battery": ("B", "bold white on magenta", "battery low"),
}
STAGE_STYLES: dict[ShowStage, str] = {
    ShowStage.IDLE: "grey50",
    ShowStage.WAITING: "blue",
    ShowStage.TAKEOFF: "cyan",
    ShowStage.SHOW: "green",
    ShowStage.LANDING: "cyan",
    ShowStage.LANDED: "dark_green",
    ShowStage.HOLD: "yellow",
    ShowStage.RTL: "magenta",
    ShowStage.ERROR: "red",
}
LOST_STYLE = "bold white on red"


def drone_condition(state: DroneState, now_s: float, deviation_m: float | None, limits: DashboardLimits) -> str | None:
    """The first :data:`CONDITIONS` key that holds for ``state``, or None when the drone is fine."""
    if state.lost(now_s, limits.link_timeout_s):
        return "link"
    if state.stage == ShowStage.ERROR:
        return "error"
    if deviation_m is not None and deviation_m > limits.bubble_m:
        return "deviation"
    if state.fix_type != RTK_FIXED:
        return "rtk"
    if state.battery_pct < limits.battery_low_pct:
        return "battery"
    return None


def countdown_text(show_time_s: float | None) -> Text:
    """``T-00:12.3`` during the countdown, ``T+01:05.0`` once started, or a note when no start is set."""
    if show_time_s is None:
        return Text("no GPS start time set", style="grey50")
    sign = "-" if show_time_s < 0 else "+"
    minutes, seconds = divmod(abs(show_time_s), 60.0)
    style = "bold yellow" if show_time_s < 0 else "bold green"
    return Text(f"T{sign}{int(minutes):02d}:{seconds:04.1f}", style=style)


# -- the dashboard -------------------------------------------------------------------------------


class Dashboard:
    """Renders a :class:`StationView` and turns keys into confirmed :class:`OperatorActions`.

    ``await dashboard.run(stop)`` shows it live until ``stop`` is set; :meth:`render` and
    :meth:`press` are the same logic without a terminal (tests, replay, benchmarks).
    """

    KEYS = {"a": "abort", "l": "land", "r": "return", "h": "hold", "c": "continue"}
    SLOT_KEY = "s"
    CONFIRM_TIMEOUT_S = 5.0
    """How long a confirmation (or a slot being typed) waits for the operator's next key."""
    LISTED_PROBLEMS = 8
    LISTED_ALERTS = 8

    def __init__(
        self,
        view: StationView,
        actions: OperatorActions | None = None,
        limits: DashboardLimits = DashboardLimits(),
        columns: int = 50,
        refresh_hz: float = 4.0,
    ) -> None:
        self.view = view
        self.actions = actions
        self.limits = limits
        self.columns = columns
        self.refresh_hz = refresh_hz
        self.pending: str | None = None
        """The action waiting for ``y`` (``land slot`` with :attr:`pending_slot`), or ``slot?`` while a slot is typed."""
        self.pending_slot: int | None = None
        self.typed = ""
        self.pending_since_s = 0.0
        self.status = Text("")

    # -- keys ------------------------------------------------------------------------------------

    def press(self, key: str) -> None:
        """One key from the operator: ``a``/``l``/``r``/``h``/``c`` ask to confirm; ``s`` asks for a slot (digits,
        Backspace, Enter), then to confirm; ``y`` confirms; anything else cancels."""
        now = time.monotonic()
        if self.pending is not None and now - self.pending_since_s > self.CONFIRM_TIMEOUT_S:
            self._cancel("confirmation timed out")
        if self.pending == "slot?":
            self._type_slot(key, now)
        elif self.pending is not None:
            if key.lower() == "y":
                name, slot, self.pending = self.pending, self.pending_slot, None
                self._invoke(name, slot)
            else:
                self._cancel("cancelled")
        elif key.lower() == self.SLOT_KEY:
            if self._offer("land slot", now):
                self.pending, self.typed = "slot?", ""
                self._ask_slot()
        elif (name := self.KEYS.get(key.lower())) is not None and self._offer(name, now):
            self.pending = name
            self.status = Text(f"Confirm {name.upper()} of the whole fleet? press y to confirm, any other key cancels",
                               style="bold white on red")

    def _offer(self, name: str, now: float) -> bool:
        """Whether ``name`` can be asked for here (else the status says why); starts the confirmation clock."""
        if self.actions is None or not self.actions.available(name):
            self.status = Text(f"{name}: not available on this view", style="grey50")
            return False
        self.pending_since_s = now
        return True

    def _type_slot(self, key: str, now: float) -> None:
        self.pending_since_s = now
        if key.isdigit() and len(self.typed) < 5:
            self.typed += key
            self._ask_slot()
        elif key in ("\x7f", "\b"):
            self.typed = self.typed[:-1]
            self._ask_slot()
        elif key in ("\r", "\n") and self.typed:
            self.pending, self.pending_slot = "land slot", int(self.typed)
            self.status = Text(f"Confirm LAND of slot {self.pending_slot}? press y to confirm, any other key cancels",
                               style="bold white on red")
        else:
            self._cancel("cancelled")

    def _ask_slot(self) -> None:
        self.status = Text(f"Land which show slot? {self.typed}_  (digits, Enter; any other key cancels)",
                           style="bold black on yellow")

    def _cancel(self, why: str) -> None:
        name = "land slot" if self.pending == "slot?" else self.pending
        self.status = Text(f"{name}: {why}", style="grey50")
        self.pending, self.pending_slot = None, None

    def _invoke(self, name: str, slot: int | None) -> None:
        self.actions.invoke(name, slot)
        text = f"land {slot}" if name == "land slot" else name
        self.view.emit("command", text, "dashboard")
        self.status = Text(f"{text.upper()} sent", style="bold red")

    # -- rendering -------------------------------------------------------------------------------

    def render(self) -> Group:
        """The whole dashboard as one rich renderable."""
        view = self.view
        now = view.now_s()
        deviations = view.deviation_m()
        states = list(view.fleet.values())
        conditions = [drone_condition(s, now, deviations.get(s.drone_id), self.limits) for s in states]
        header = Text.assemble(
            (f"{view.name}  ", "bold"), (f"{view.label}  " if view.label else "", "bold magenta"),
            (f"phase {view.phase()}  ", "bold cyan"), countdown_text(view.show_time_s()),
            f"  {len(states)} drones",
        )
        return Group(
            header,
            Panel(self._grid(states, conditions), title="fleet", title_align="left"),
            self._counts(states, conditions),
            self._problems(states, conditions, now),
            self._alerts(),
            self._footer(),
        )

    def _grid(self, states: list[DroneState], conditions: list[str | None]) -> Text:
        grid = Text(no_wrap=True)
        for k, (state, condition) in enumerate(zip(states, conditions)):
            if k and k % self.columns == 0:
                grid.append("\n")
            if condition is None:
                grid.append("●", STAGE_STYLES.get(state.stage, "white"))
            else:
                glyph, style, _ = CONDITIONS[condition]
                grid.append(glyph, style)
            grid.append(" ")
        return grid

    def _counts(self, states: list[DroneState], conditions: list[str | None]) -> Table:
        """Drones per stage (the LOST ones as LOST, not in their last stage), then per condition."""
        stages = Counter(s.stage for s, c in zip(states, conditions) if c != "link")
        cells = [Text(f"{stage_name(s)} {n}", STAGE_STYLES.get(s, "white")) for s, n in sorted(stages.items())]
        lost = conditions.count("link")
        problems = Counter(c for c in conditions if c is not None)
        table = Table.grid(padding=(0, 2))
        table.add_row(*cells, *([Text(f"LOST {lost}", LOST_STYLE)] if lost else []))
        table.add_row(*(Text(f"{CONDITIONS[c][2]} {problems[c]}", CONDITIONS[c][1]) for c in CONDITIONS if problems[c]))
        return table

    def _problems(self, states: list[DroneState], conditions: list[str | None], now_s: float) -> Text:
        flagged = [(s, c) for s, c in zip(states, conditions) if c is not None]
        text = Text()
        for state, condition in flagged[: self.LISTED_PROBLEMS]:
            text.append(f"{CONDITIONS[condition][2]}: ", CONDITIONS[condition][1])
            stage = stage_name(state.stage)
            if condition == "link":
                stage = f"LOST, silent for {state.link_age_s(now_s):.1f} s, last stage {stage}"
            text.append(f"{state.drone_id} ({stage}, battery {_pct(state.battery_pct)})\n")
        if len(flagged) > self.LISTED_PROBLEMS:
            text.append(f"... and {len(flagged) - self.LISTED_PROBLEMS} more\n", "grey50")
        return text

    def _alerts(self) -> Panel:
        recent = list(self.view.alerts)[-self.LISTED_ALERTS:]
        body = Text("\n".join(f"{time.strftime('%H:%M:%S', time.localtime(a.t_unix))} {a.text}" for a in recent)
                    or "no alerts", style="yellow" if recent else "grey50")
        return Panel(body, title=f"alerts ({len(self.view.alerts)})", title_align="left")

    def _footer(self) -> Text:
        keys = Text("[a] abort  [l] land all  [r] return all  [h] hold all  [c] continue  [s] land one slot  [q] close the view",
                    style="bold")
        return Text.assemble(keys, "   ", self.status)

    # -- live ------------------------------------------------------------------------------------

    async def run(self, stop: asyncio.Event, console: Console | None = None, keys: bool = True) -> None:
        """Show the dashboard until ``stop`` is set (or ``q`` is pressed); reads keys from a terminal stdin."""
        period_s = 1.0 / self.refresh_hz
        with Live(self.render(), console=console, auto_refresh=False, transient=False) as live, \
                _terminal_keys(self._on_key(stop) if keys else None):
            while not stop.is_set():
                live.update(self.render(), refresh=True)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), period_s)
            live.update(self.render(), refresh=True)

    def _on_key(self, stop: asyncio.Event) -> Callable[[str], None]:
        def on_key(key: str) -> None:
            if key == "q" and self.pending is None:
                stop.set()
            else:
                self.press(key)

        return on_key


def _pct(value: float) -> str:
    return "?" if math.isnan(value) else f"{value:.0f} %"


@contextlib.contextmanager
def _terminal_keys(on_key: Callable[[str], None] | None):
    """Deliver single key presses from a terminal stdin to ``on_key`` (cbreak mode, restored on exit)."""
    if on_key is None or not sys.stdin.isatty():
        yield
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    loop = asyncio.get_running_loop()
    tty.setcbreak(fd)

    def readable() -> None:
        for key in os.read(fd, 64).decode(errors="ignore"):
            on_key(key)

    loop.add_reader(fd, readable)
    try:
        yield
    finally:
        loop.remove_reader(fd)
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
