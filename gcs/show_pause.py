"""The show's synchronised pause, a part of :class:`gcs.workflow.ShowWorkflow`.

``hold`` and ``continue`` after the start, an ``abort`` under ``abort: hold`` and ``rtk_loss: hold`` ramp the show's
time to rest (or back) on every flying drone from one named instant (DO_PAUSE_CONTINUE), with several stations
on every station's drones (:attr:`ShowPause.share_pause`).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable

import numpy as np

from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID
from fleet.mavlink.commands import MavCmd, MavResult, pause_continue
from fleet.show_clock import PAUSE_SHOW_TIME_S
from fleet.stage import ShowStage
from fleet.state import LINK_LOST_S, DroneId
from gcs.commands import CommandClient
from gcs.monitor import MonitorSample, ShowMonitor, holding_on_rtk_loss
from gcs.retry import Backoff

PAUSE_LEAD_S = 1.0
"""A pause (or continue) begins this long after the station sends it, on every drone at once. It covers
the copies and retries below: at 20 % uplink loss a drone misses all 3 copies and the 4 attempts of
the first 0.75 s with p = 0.2**7 < 2e-5 (a drone that gets it late applies it at once, and is reported)."""
RTK_RESUME_AFTER_S = 5.0
"""Under ``rtk_loss: hold``, a show paused because a drone lost RTK fixed continues by itself once every
drone has been RTK fixed again for this long: its own planned ending lands it collision-free, which a
vertical landing from a 3D formation (``land``, or the landing timeout) is not."""
PAUSE_EXTRA_COPIES = 2
"""Unacknowledged DO_PAUSE_CONTINUEs sent to every drone before the acknowledged one (repeats are harmless)."""
PAUSE_BACKOFF = Backoff(max_retries=12, base_timeout_s=0.25, factor=1.0, max_timeout_s=0.25, skip_lost_s=LINK_LOST_S)
"""Pause retries: every 0.25 s for 3.25 s, so that several fall within the lead (a LOST drone: the first only)."""


class ShowPause:
    """Pausing and continuing the show's time in step; the workflow's monitor loop calls it."""

    def _init_pause(self) -> None:
        self.show_held = False
        """Whether the whole show was paused (by the operator, or on a drone's RTK loss) and not continued since."""
        self.paused_on_rtk_loss = False
        """The show is paused because a drone lost RTK fixed, and no operator command came since: it
        continues by itself once RTK fixed is back everywhere (RTK_RESUME_AFTER_S)."""
        self._rtk_back_since_s: float | None = None
        self.share_pause: Callable[[bool, int, bool], None] | None = None
        """Several stations: sends a continue (True) or pause (False) at a GPS instant (ms), and whether the
        operator asked for it, to every station, this one included; each applies it by :meth:`fleet_pause`."""
        self._fleet_pauses: list[tuple[bool, int]] = []
        self._clock_changed = asyncio.Event()
        self._pause_retries: asyncio.Task | None = None
        """The acknowledged sending of the last pause or continue: a newer one stops it (its retries would be stale)."""

    def note_armed(self, drones: list[DroneId]) -> None:
        """``drones`` acknowledged arming: the fleet record says armed now, so that a pause in the next second
        reaches them (their own HEARTBEAT, at 1 Hz, says so up to a second later)."""
        for drone in drones:
            self.link.fleet[drone].armed = True

    def _show_hold_due(self, sample: MonitorSample) -> bool:
        """Under ``rtk_loss: hold``, whether a drone flies the show without RTK fixed (or is in HOLD on its
        own): then the whole show pauses, in step, before that drone's fallback pauses it alone."""
        if self.assets.policy.rtk_loss != "hold" or self.show_held or self.result.aborted or sample.t_s < 0:
            return False
        return bool(holding_on_rtk_loss(sample).any())

    def _rtk_resume_due(self, sample: MonitorSample) -> bool:
        """Whether a show paused on RTK loss (and not since commanded by the operator) should continue:
        no drone has been without RTK fixed for RTK_RESUME_AFTER_S."""
        if not self.paused_on_rtk_loss or self.result.aborted or holding_on_rtk_loss(sample).any():
            self._rtk_back_since_s = None
            return False
        now_s = time.monotonic()
        if self._rtk_back_since_s is None:
            self._rtk_back_since_s = now_s
        return now_s - self._rtk_back_since_s >= RTK_RESUME_AFTER_S

    async def _hold_show(self, drones: list[DroneId], sample: MonitorSample, monitor: ShowMonitor) -> None:
        """Pause the whole show in step (:meth:`pause_show`) because a drone lost RTK fixed; the operator then lands or continues."""
        held = [f"{drones[i]} slot {monitor.slots[i]}" for i in np.flatnonzero(holding_on_rtk_loss(sample))]
        named = ", ".join(held[:3]) + (f" and {len(held) - 3} more" if len(held) > 3 else "")
        monitor.alert(
            f"fleet: {named} without RTK fixed at show time {sample.show_time_s:.1f} s: pausing the whole show "
            f"(rtk_loss: hold); it continues once RTK fixed is back for {RTK_RESUME_AFTER_S:.0f} s, or 'continue' / 'land'"
        )
        await self.pause_show(drones, sample, resume=False)

    async def pause_show(self, drones: list[DroneId], sample: MonitorSample, resume: bool, by_operator: bool = False) -> None:
        """Pause (or continue) the show's time on every flying drone in step, from the instant PAUSE_LEAD_S
        from now (:meth:`apply_pause`); with several stations (:attr:`share_pause`) on every station's drones,
        returning once this station's clock has it (at most PAUSE_LEAD_S later). A pause of a show with stored
        landings begins up to a grid step later, so that it rests on a grid point (:meth:`_rest_on_grid`)."""
        at_gps_ms = round((self.fleet_gps_now_s(drones) + PAUSE_LEAD_S) * 1000)
        if not resume:
            at_gps_ms = self._rest_on_grid(at_gps_ms)
        if self.share_pause is None:
            await self.apply_pause(drones, sample, resume, at_gps_ms)
        elif self.show_clock.target_rate == float(resume):
            self._say_unchanged(resume)
        else:
            self.show_held = not resume
            self.share_pause(resume, at_gps_ms, by_operator)
            await self.wait_for_rate(float(resume), PAUSE_LEAD_S)

    async def wait_for_rate(self, rate: float, timeout_s: float) -> bool:
        """Whether the show clock's target rate is ``rate`` (0: paused) within ``timeout_s``; a pause or continue
        relayed by a station (:meth:`fleet_pause`) reaches the clock at the monitor loop's next pass."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(max(timeout_s, 0.0)):
                while self.show_clock.target_rate != rate:
                    await self._clock_changed.wait()
        return self.show_clock.target_rate == rate

    def _rest_on_grid(self, at_gps_ms: int) -> int:
        """The first pause instant (GPS ms) at or after ``at_gps_ms`` from which the show comes to rest on a
        point of its landing grid (the rest is PAUSE_SHOW_TIME_S of show time after the pause begins at rate 1),
        so that a landing from it is the stored one; ``at_gps_ms`` itself if the show has no stored landings,
        does not run at rate 1 then (a continue's ramp) or is past the grid."""
        landings, start_gps_s = self.assets.landings, self.result.start_gps_s
        if landings is None or start_gps_s is None or not self.plans_landing or self.show_clock.target_rate != 1.0:
            return at_gps_ms
        at_s = at_gps_ms / 1000 - start_gps_s
        if self.show_clock.rate(at_s) != (1.0, 0.0):
            return at_gps_ms
        show_time_s = float(self.show_clock.show_time(at_s))
        rest_s = landings.rest_time_from(show_time_s + PAUSE_SHOW_TIME_S)
        if rest_s is None:
            return at_gps_ms
        return round((start_gps_s + at_s + rest_s - PAUSE_SHOW_TIME_S - show_time_s) * 1000)

    async def pause_acknowledged(self) -> None:
        """Until the last pause or continue's acknowledged sending is over: every drone applied it, or its retries ran out."""
        if self._pause_retries is not None:
            await asyncio.wait([self._pause_retries])

    def _say_unchanged(self, resume: bool) -> None:
        self.say(f"{'continue' if resume else 'pause'}: the show is {'not paused' if resume else 'already paused'}")

    def fleet_pause(self, resume: bool, at_gps_ms: int, by_operator: bool) -> None:
        """A pause or continue for every station's drones (:attr:`share_pause`), applied in the order they
        come; one an operator asked for ends this station's waiting for RTK fixed to continue by itself."""
        if by_operator:
            self.paused_on_rtk_loss = False
        self._fleet_pauses.append((resume, at_gps_ms))

    async def apply_pause(self, drones: list[DroneId], sample: MonitorSample, resume: bool, at_gps_ms: int) -> None:
        """DO_PAUSE_CONTINUE to every flying drone naming the instant ``at_gps_ms`` (GPS ms),
        PAUSE_EXTRA_COPIES unacknowledged copies, then acknowledged with PAUSE_BACKOFF. A drone that
        applied it late is reported (an alert and ``result.pause_late_ms``)."""
        verb = "continue" if resume else "pause"
        at_s = float(np.float32(at_gps_ms / 1000 - self.result.start_gps_s))  # as the drones read it
        if not self.show_clock.change_rate(at_s, float(resume)):
            self._say_unchanged(resume)
            return
        self._clock_changed.set()  # wakes every pause_show waiting for it
        self._clock_changed.clear()
        self.show_held = not resume
        flying = [d for d, armed, done in zip(drones, sample.armed, sample.done) if armed and not done]
        for _ in range(PAUSE_EXTRA_COPIES):
            for drone in flying:
                self.link.send(drone, pause_continue(drone.sysid, AUTOPILOT_COMPONENT_ID, resume, at_s))
        if self._pause_retries is not None:
            self._pause_retries.cancel()  # its retries would name an older instant than this one
        retries = self._pause_retries = asyncio.create_task(
            CommandClient(self.link, PAUSE_BACKOFF).command_fleet(flying, MavCmd.DO_PAUSE_CONTINUE, (float(resume), at_s)))
        try:
            await asyncio.wait([retries])
        except asyncio.CancelledError:
            retries.cancel()
            raise
        if retries.cancelled():
            self.say(f"show {verb} at {at_s:.3f} s: a newer pause or continue took over before every drone acknowledged it")
            return
        outcome = retries.result()
        late_ms = {d: ms for d, ms in outcome.ack_detail.items() if ms > 0}
        self.say(
            f"show {verb} at {at_s:.3f} s after the start: {len(outcome.accepted)}/{len(flying)} acknowledged, "
            f"{len(late_ms)} applied it late"
        )
        for drone, ms in late_ms.items():
            self.result.pause_late_ms[str(drone)] = ms
            self._show_monitor.alert(f"drone {drone}: {verb} applied {ms} ms late, out of step with the show")
        for drone, result in outcome.refused.items():  # e.g. already landing on 'land SLOT': not a failure
            self.say(f"drone {drone}: {verb} refused ({MavResult(result).name}, stage {ShowStage(self.link.fleet[drone].stage).name})")
        for drone in outcome.silent:
            self.result.fail(drone, f"show {verb} not acknowledged")
