"""The onboard agent: the drone-side endpoint (``fleet.drone.endpoint``) on a stock autopilot reached through MAVSDK.

    agent = Agent("serial:///dev/ttyAMA0:921600", listen=("0.0.0.0", 14555), gcs=(host, 14550))
    await agent.start()  # the autopilot connected, the station can reach the drone on agent.port
    ...
    await agent.close()

One agent runs per drone, on its companion computer. It presents the droneshow protocol to the
station on ``listen`` and flies the stored show on the autopilot (``MavsdkAutopilot``): the core
ticks on an absolute 25 Hz schedule, so a late tick never shifts the ones after it, and that schedule is
moved to tick at each instant the show names (its start, a pause or continue, a landing's activation), so
that the first setpoint reflecting it leaves at that instant instead of up to one period later.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque
from collections.abc import Callable

import numpy as np

from fleet.drone.autopilot import Activity
from fleet.drone.endpoint import Address, DroneEndpoint
from fleet.drone.mavsdk_autopilot import AGENT_SYSTEM_ID, MavsdkAutopilot
from fleet.drone.streams import StreamScheduler
from fleet.drone.telemetry import statustext
from fleet.mavlink.codec import mavlink2
from fleet.mavlink.commands import MavResult
from fleet.stage import ShowStage

log = logging.getLogger(__name__)

SETPOINT_RATE_HZ = 25.0
SETPOINT_PERIOD_S = 1.0 / SETPOINT_RATE_HZ
ARM_LEAD_S = 2.0
"""The autopilot is armed this long before the GPS start time (``MavsdkAutopilot.arm_for_start``): enough for
its arming and mode commands to be acknowledged, well inside PX4's COM_DISARM_PRFLT and ArduPilot's DISARM_DELAY."""
_ALIVE = np.ones(1, dtype=bool)
_FLYING_STAGES = (ShowStage.TAKEOFF, ShowStage.SHOW, ShowStage.LANDING, ShowStage.HOLD)
_COMING_DOWN = (Activity.LANDING, Activity.RETURNING, Activity.FALLING)
"""A touchdown is the ground after one of these (an armed drone on the ground, about to take off, is none)."""


class AgentEndpoint(DroneEndpoint):
    """The endpoint of one drone flown by its agent: the core, plus what only a real autopilot link needs.

    While the link to the autopilot is lost the core does not run, the drone reports no fix and,
    if it was flying the show, stage HOLD (its autopilot holds on its own once the setpoints stop):
    the station alerts and applies its RTK-loss policy (``rtk_loss: hold`` pauses the whole show).
    When the link is back, the stage it had returns. A touchdown (the ground after landing, returning or falling) is seen in the autopilot's
    telemetry (the simulator's physics reports it to its drones; here nothing else would).
    """

    def __init__(
        self, autopilot: MavsdkAutopilot, number: int, gcs: Address, signing_key: bytes | None = None,
        on_instant_named: Callable[[], None] = lambda: None,
    ) -> None:  # fmt: skip
        loop = asyncio.get_running_loop()
        super().__init__(autopilot, number, gcs, StreamScheduler(1, loop.time(), seed=number), 0, signing_key)
        self.on_instant_named = on_instant_named
        """Called after each command that may name a new instant (``next_instant_gps_s``: a pause, a landing)."""
        self._stage_before_loss: ShowStage | None = None
        self._coming_down = False  # landing, returning or falling at the last tick
        self.link_losses = 0

    def tick(self, gps_time_s: float | None = None) -> None:
        """One tick of the core at GPS time ``gps_time_s`` (default: the autopilot's GNSS time now)."""
        self.autopilot.loop_ticked()
        if self.autopilot.link_lost:
            self.gps_time_s = self.autopilot.gps_time_s() if gps_time_s is None else gps_time_s
            if self._stage_before_loss is None:
                self._stage_before_loss = self.stage
                if self.stage in _FLYING_STAGES:
                    self.stage = ShowStage.HOLD
                self.link_losses += 1
                log.error("drone %d %s: autopilot link lost", self.number, self._stage_before_loss.name)
                self.send(statustext("autopilot link lost", mavlink2.MAV_SEVERITY_CRITICAL))
            return
        if self._stage_before_loss is not None:
            self.stage, self._stage_before_loss = self._stage_before_loss, None
            log.warning("drone %d %s: autopilot link back", self.number, self.stage.name)
        self._prepare_autopilot()
        stage = self.stage
        super().tick(gps_time_s)
        if self.stage != stage:
            log.info("drone %d: stage %s", self.number, self.stage.name)
        activity = self.autopilot.activity
        if self._coming_down and activity == Activity.GROUND and self.stage != ShowStage.LANDED:
            self.on_touchdown()
        self._coming_down = activity in _COMING_DOWN

    def request_pause(self, resume: bool, at_s: float) -> tuple[MavResult, int]:
        result = super().request_pause(resume, at_s)
        self.on_instant_named()
        return result

    def request_landing(self, show_id: int, at_s: float) -> tuple[MavResult, int]:
        result = super().request_landing(show_id, at_s)
        self.on_instant_named()
        return result

    def _prepare_autopilot(self) -> None:
        """Arm the autopilot ARM_LEAD_S before the start; disarm it on the ground when the core is not armed."""
        if self.stage == ShowStage.WAITING:
            start_s = self.params.start_time_gps_s()
            if start_s is not None and start_s - self.autopilot.gps_time_s() <= ARM_LEAD_S:
                self.autopilot.arm_for_start()
        elif not self.armed:
            self.autopilot.disarm_on_ground()


class Agent:
    """The agent for the autopilot at ``autopilot_url``, serving the station at ``gcs`` on ``listen``;
    ``autopilot_params`` are written to the autopilot when it connects (e.g. its failsafe actions);
    ``system_id`` is the agent's own towards the autopilot (``mavsdk_autopilot.AGENT_SYSTEM_ID``)."""

    def __init__(
        self, autopilot_url: str, listen: Address, gcs: Address, signing_key: bytes | None = None,
        autopilot_params: dict[str, int | float] | None = None, system_id: int = AGENT_SYSTEM_ID,
    ) -> None:  # fmt: skip
        self.autopilot = MavsdkAutopilot(autopilot_url, system_id)
        self.autopilot_params = autopilot_params or {}
        self.listen = listen
        self.gcs = gcs
        self.signing_key = signing_key
        self.endpoint: AgentEndpoint | None = None
        self.tick_lateness_s: deque[float] = deque(maxlen=100_000)  # how late the setpoint loop woke for each tick (s)
        self._transport: asyncio.DatagramTransport | None = None
        self._tasks: list[asyncio.Task] = []
        self._wake: asyncio.Future | None = None  # the setpoint loop's sleep, while it sleeps

    @property
    def port(self) -> int:
        """The UDP port the station reaches this drone on."""
        return self.endpoint.port

    async def start(self) -> None:
        """Connect to the autopilot (its EKF origin and GNSS time known), then listen and tick."""
        await self.autopilot.start()
        await self.autopilot.set_params(self.autopilot_params)
        loop = asyncio.get_running_loop()
        number = (self.autopilot.system_id - 1) % 250  # the station sees the autopilot's system id
        self.endpoint = AgentEndpoint(self.autopilot, number, self.gcs, self.signing_key, self._wake_setpoint_loop)
        self._transport, _ = await loop.create_datagram_endpoint(lambda: self.endpoint, local_addr=self.listen)
        self._tasks = [asyncio.create_task(self._tick_setpoints(), name="agent-setpoints")]

    def spacing_line(self) -> str:
        """One line on the setpoints sent: how many, percentiles of their spacing (ms), and of how late the setpoint
        loop woke for its ticks (ms: the share of the spacing's jitter that is this process's, not MAVSDK's or the link's)."""
        spacing_ms = 1000 * np.asarray(self.autopilot.setpoint_spacing_s)
        if not spacing_ms.size:
            return "agent: no setpoints sent"
        p1, p50, p99, top = np.percentile(spacing_ms, (1, 50, 99, 100))
        late50, late99, late_top = np.percentile(1000 * np.asarray(self.tick_lateness_s), (50, 99, 100))
        return (f"agent: {spacing_ms.size + 1} setpoints, spacing ms p1 {p1:.1f} p50 {p50:.1f} p99 {p99:.1f} max {top:.1f}; "
                f"tick lateness ms p50 {late50:.1f} p99 {late99:.1f} max {late_top:.1f}")

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._transport is not None:
            self._transport.close()
        await self.autopilot.close()

    def _send_due_telemetry(self) -> None:
        endpoint = self.endpoint
        for _, msg_id in endpoint.streams.pop_due(endpoint.now(), _ALIVE):
            endpoint.send_stream(msg_id)

    async def _tick_setpoints(self) -> None:
        """The core's tick at deadlines k * SETPOINT_PERIOD_S from the last named instant (the core's
        ``next_instant_gps_s``: the grid is moved so that a tick falls on it, and that tick is given a GPS time
        no earlier than the instant, even if the GNSS clock moved a little while it slept); a late tick does not
        move the next deadline, ticks missed altogether are skipped. A command that names a new instant wakes
        the loop to look again. The telemetry due to the station leaves after each tick's setpoint: its streams run
        at 4 Hz or less and each message is built (its time stamps read) as it leaves, so 40 ms costs no accuracy,
        and one wake-up serves both (the loop's wake-ups were the largest share of an agent's CPU)."""
        loop = asyncio.get_running_loop()
        endpoint, autopilot = self.endpoint, self.autopilot
        deadline = loop.time()
        ticked_instant_gps_s = -math.inf  # the last named instant ticked (once, even if that tick failed)
        while True:
            now = loop.time()
            if now - deadline > SETPOINT_PERIOD_S:
                deadline += SETPOINT_PERIOD_S * int((now - deadline) / SETPOINT_PERIOD_S)
            wake_s, instant_gps_s = deadline, endpoint.next_instant_gps_s()
            if instant_gps_s is not None and instant_gps_s > ticked_instant_gps_s:
                wake_s = min(deadline, now + instant_gps_s - autopilot.gps_time_s())
            if wake_s == deadline:
                instant_gps_s = None
            if not await self._sleep_until(wake_s):
                continue  # woken by a newly named instant
            self.tick_lateness_s.append(loop.time() - wake_s)
            if instant_gps_s is not None:
                ticked_instant_gps_s = instant_gps_s
            try:
                endpoint.tick(None if instant_gps_s is None else max(autopilot.gps_time_s(), instant_gps_s))
            except Exception:  # noqa: BLE001 - one bad tick must not stop the drone
                log.exception("agent: setpoint tick failed")
            try:  # after the setpoint has left
                self._send_due_telemetry()
            except Exception:  # noqa: BLE001
                log.exception("agent: telemetry failed")
            deadline = wake_s + SETPOINT_PERIOD_S

    async def _sleep_until(self, deadline_s: float) -> bool:
        """Sleep until loop time ``deadline_s``: True, or False when ``_wake_setpoint_loop`` woke it before."""
        loop = asyncio.get_running_loop()
        self._wake = woken = loop.create_future()
        timer = loop.call_at(deadline_s, _resolve, woken, True)
        try:
            return await woken
        finally:
            timer.cancel()
            self._wake = None

    def _wake_setpoint_loop(self) -> None:
        if self._wake is not None:
            _resolve(self._wake, False)


def _resolve(future: asyncio.Future, value: bool) -> None:
    if not future.done():
        future.set_result(value)
