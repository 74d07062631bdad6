"""Onboard agents for ``droneshow rehearse --agents``: one ``droneshow agent`` process per simulated stock autopilot.

    agents = AgentProcesses(autopilot_ports, gcs=(host, port))
    await agents.start()  # every agent ready: the station flies the show on them
    ...
    await agents.close()

Each agent reaches its simulated PX4 or ArduPilot on loopback, directly or, when the rehearsal cuts
that link, through an ``AutopilotRelay`` in this process. On exit each agent prints the spacing of
the setpoints it sent, which ``figures`` gathers.
``AgentFaults`` are the rehearsal's faults of the agents themselves: a process killed, or its
autopilot link cut, a given time after that drone's stage became SHOW (each agent logs its stage changes).
``wire_spacing_ms`` and ``setpoint_delay_s`` read the setpoints' arrivals at the simulated autopilots
(the truth record's ``setpoint_arrivals_gps_s``, ``sitl.stock.setpoint_arrivals``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import random
import re
import signal
import socket
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from fleet.drone.mavsdk_autopilot import AGENT_SYSTEM_ID

log = logging.getLogger("droneshow.rehearse")

HOST = "127.0.0.1"
AGENT_READY_TIMEOUT_S = 60.0
AGENT_STOP_TIMEOUT_S = 10.0
PORT_BLOCK_ATTEMPTS = 20
STREAM_GAP_S = 1.0
"""Setpoints further apart than this belong to different streams (e.g. before and after a landing)."""
_READY = re.compile(r"agent: drone (\d+) \((\w+)\) ready on ([\d.]+):(\d+)")
_STAGE = re.compile(r"drone (\d+): stage (\w+)")
_CLOCK_CHANGE = re.compile(r"show (pause|continue) at ([-\d.]+) s after the start")
_REALTIME_REFUSED = re.compile(r"real-time scheduling .* (not permitted|unavailable)")
_SPACING = re.compile(r"agent: (\d+) setpoints, spacing ms p1 ([\d.]+) p50 ([\d.]+) p99 ([\d.]+) max ([\d.]+); "
                      r"tick lateness ms p50 ([-\d.]+) p99 ([-\d.]+) max ([-\d.]+)")


@dataclass(frozen=True)
class AgentFaults:
    """Per drone index: seconds after its stage became SHOW at which its agent is killed (SIGKILL),
    or its autopilot link is cut for (after_s, duration_s)."""

    kill_after_s: dict[int, float] = field(default_factory=dict)
    cut_link: dict[int, tuple[float, float]] = field(default_factory=dict)


FAILSAFE_PARAMS: dict[str, dict[str, int | float]] = {
    "px4": {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4},
    "ardupilot": {"GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 5.0, "SYSID_MYGCS": AGENT_SYSTEM_ID,
                  "SYSID_ENFORCE": 1},
}
"""What each agent writes to its simulated autopilot (``droneshow agent --param``), as docs/agent.md tells a
crew: PX4 lands 1 s + COM_FAIL_ACT_T after its setpoints stop; ArduPilot drops the feed-forward after
GUID_TIMEOUT and holds its last target, lands 5 s after its agent's heartbeats stop (GCS failsafe: the agent's
system id is SYSID_MYGCS), and hears no other system than itself and the agent (SYSID_ENFORCE)."""


@dataclass(frozen=True)
class AgentOptions:
    """A rehearsal on stock autopilots: which one ("px4", "ardupilot"), the agents' faults, and whether they run under
    real-time scheduling (``droneshow agent --realtime``)."""

    autopilot: str
    faults: AgentFaults = AgentFaults()
    realtime: bool = False

    @property
    def params(self) -> dict[str, int | float]:
        return FAILSAFE_PARAMS[self.autopilot]


def free_port_block(n: int) -> int:
    """A base port B with UDP ports B..B+n-1 free on loopback now (to hand to ``droneshow sitl --base-port``)."""
    for _ in range(PORT_BLOCK_ATTEMPTS):
        base = random.randrange(20000, 60000 - n)
        sockets = []
        try:
            for port in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind((HOST, port))
            return base
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise RuntimeError(f"no block of {n} free UDP ports found on {HOST}")


class AutopilotRelay(asyncio.DatagramProtocol):
    """A loopback UDP relay between one agent and its autopilot that can drop everything for a while (``cut``)."""

    def __init__(self, autopilot: tuple[str, int]) -> None:
        self.autopilot = autopilot
        self.agent: tuple[str, int] | None = None
        self.cut = False
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.cut:
            return
        if addr == self.autopilot:
            if self.agent is not None:
                self.transport.sendto(data, self.agent)
        else:
            self.agent = addr
            self.transport.sendto(data, self.autopilot)


class AgentProcesses:
    """One agent process per autopilot port; ``endpoints`` are where the station reaches them."""

    def __init__(
        self, autopilot_ports: list[int], gcs: tuple[str, int], faults: AgentFaults = AgentFaults(),
        params: dict[str, int | float] | None = None, realtime: bool = False,
    ) -> None:  # fmt: skip
        self.autopilot_ports = autopilot_ports
        self.realtime = realtime
        self.gcs = gcs
        self.params = params or {}
        self.faults = faults
        self.spacing_ms: list[tuple[float, ...]] = []
        """Per agent that reported it on exit: setpoint spacing p1, p50, p99, max, its loop's tick lateness p50, p99, max (ms)."""
        self._killed: set[int] = set()
        self.realtime_refused = 0
        """Agents that asked for real-time scheduling and were refused it (they run at normal priority)."""
        self.cpu_fraction: list[float] = []
        """Per agent: CPU time over wall time from ready to stop (of one core)."""
        self.processes: list[asyncio.subprocess.Process] = []
        self.endpoints: list[tuple[str, int]] = []
        self.events: list[tuple[float, int, str]] = []
        """(unix time, drone index, what) of the faults applied."""
        self.relays: dict[int, AutopilotRelay] = {}
        self._ready_s = 0.0
        self._tasks: list[asyncio.Task] = []

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        for k, port in enumerate(self.autopilot_ports):
            target = port
            if k in self.faults.cut_link:
                relay = AutopilotRelay((HOST, port))
                transport, _ = await loop.create_datagram_endpoint(lambda r=relay: r, local_addr=(HOST, 0))
                self.relays[k] = relay
                target = transport.get_extra_info("sockname")[1]
            command = [sys.executable, "-m", "gcs.cli", "agent", "--autopilot", f"udpout://{HOST}:{target}",
                       "--listen", f"{HOST}:0", "--gcs", f"{self.gcs[0]}:{self.gcs[1]}"]  # fmt: skip
            command += [f"--param={name}={value!r}" for name, value in self.params.items()]
            command += ["--realtime"] if self.realtime else []
            self.processes.append(await asyncio.create_subprocess_exec(
                *command, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
                stdin=asyncio.subprocess.DEVNULL, start_new_session=True,
            ))  # fmt: skip
        async with asyncio.timeout(AGENT_READY_TIMEOUT_S):
            self.endpoints = list(await asyncio.gather(*(self._wait_ready(k) for k in range(len(self.processes)))))
        self._tasks = [asyncio.create_task(self._follow(k)) for k in range(len(self.processes))]
        self._ready_s = loop.time()
        self._ready_cpu_s = [_cpu_s(p.pid) for p in self.processes]
        log.info("[agents] %d agents ready", len(self.processes))

    async def _wait_ready(self, k: int) -> tuple[str, int]:
        process = self.processes[k]
        while True:
            line = await process.stdout.readline()
            if not line:
                raise RuntimeError(f"agent {k} exited (code {await process.wait()}) before it was ready")
            text = line.decode(errors="replace")
            if _REALTIME_REFUSED.search(text):
                self.realtime_refused += 1
                log.warning("[agent %d] %s", k, text.rstrip())
            match = _READY.search(text)
            if match:
                return match.group(3), int(match.group(4))

    async def _follow(self, k: int) -> None:
        """Log agent k's output, and apply its faults once its stage is SHOW."""
        stream = self.processes[k].stdout
        while line := await stream.readline():
            text = line.decode(errors="replace").rstrip()
            log.info("[agent %d] %s", k, text)
            match = _STAGE.search(text)
            if match and match.group(2) == "SHOW":
                self._schedule_faults(k)
            spacing = _SPACING.search(text)
            if spacing:
                self.spacing_ms.append(tuple(float(g) for g in spacing.groups()[1:]))

    def _schedule_faults(self, k: int) -> None:
        loop = asyncio.get_running_loop()
        if k in self.faults.kill_after_s:
            loop.call_later(self.faults.kill_after_s.pop(k), self._kill, k)
        if k in self.faults.cut_link:
            after_s, duration_s = self.faults.cut_link.pop(k)
            loop.call_later(after_s, self._cut, k, True)
            loop.call_later(after_s + duration_s, self._cut, k, False)

    def _kill(self, k: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.processes[k].pid, signal.SIGKILL)
        self._killed.add(k)
        self.events.append((time.time(), k, "agent killed"))
        log.warning("[agents] agent %d killed (fault)", k)

    def _cut(self, k: int, cut: bool) -> None:
        self.relays[k].cut = cut
        self.events.append((time.time(), k, "link cut" if cut else "link restored"))
        log.warning("[agents] agent %d autopilot link %s (fault)", k, "cut" if cut else "restored")

    async def close(self) -> None:
        """SIGINT every agent; SIGKILL those that have not exited AGENT_STOP_TIMEOUT_S later."""
        if self._ready_s:
            wall_s = asyncio.get_running_loop().time() - self._ready_s
            self.cpu_fraction = [(_cpu_s(p.pid) - c) / wall_s for k, (p, c) in enumerate(zip(self.processes, self._ready_cpu_s))
                                 if k not in self._killed]  # fmt: skip
        for process in self.processes:
            if process.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGINT)
        if self.processes:
            _, late = await asyncio.wait([asyncio.create_task(p.wait()) for p in self.processes], timeout=AGENT_STOP_TIMEOUT_S)
            for process in self.processes:
                if process.returncode is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(process.pid, signal.SIGKILL)
            await asyncio.gather(*late)
        await asyncio.gather(*self._tasks, return_exceptions=True)  # they end with the agents' output
        for relay in self.relays.values():
            if relay.transport is not None:
                relay.transport.close()

    def figures(self) -> dict:
        """What the report adds for the agents: CPU per agent, the setpoint spacing and their loops' tick lateness
        they reported (the lowest p1, the median p50, the highest p99 and max among them), the fault events."""
        nan = float("nan")
        spacing = np.array(self.spacing_ms) if self.spacing_ms else np.full((1, 7), nan)
        return {
            "agent_cpu_fraction_max": round(max(self.cpu_fraction, default=nan), 4),
            "agent_cpu_fraction_mean": round(float(np.mean(self.cpu_fraction)) if self.cpu_fraction else nan, 4),
            "setpoint_spacing_ms": {"p1": float(spacing[:, 0].min()), "p50": float(np.median(spacing[:, 1])),
                                    "p99": float(spacing[:, 2].max()), "max": float(spacing[:, 3].max())},
            "tick_lateness_ms": {"p50": float(np.median(spacing[:, 4])), "p99": float(spacing[:, 5].max()),
                                 "max": float(spacing[:, 6].max())},  # fmt: skip
            "agent_events": [{"t_unix": t, "drone": k, "what": what} for t, k, what in self.events],
            "realtime_refused": self.realtime_refused,
        }


BACK_TO_BACK_MS = 5.0
"""Setpoints closer than this on the wire are back to back: MAVSDK's own copy of the last one (it resends it 50 ms
after the previous setpoint) followed at once by the agent's late tick."""


def wire_spacing_ms(arrivals_gps_s: np.ndarray, repeats: np.ndarray | None = None) -> np.ndarray:
    """(n, 5) per drone: p50, p99 and max of the spacing (ms) of its setpoints' arrivals within a stream, the p99 of
    their distance from ``1000 / SETPOINT_RATE_HZ`` ms, and the share (%) of spacings under BACK_TO_BACK_MS (NaN for a
    drone without two); ``arrivals_gps_s`` (n, k), NaN-padded. With ``repeats`` (n, k) bool (the truth record's
    ``setpoint_repeats``), the loop's stream only: the repeats that end a stream, after its last new setpoint, are
    left out (MAVSDK's copies of the last one, sent every 50 ms once the agent has stopped at a touchdown, a land or
    a return, until it sees the autopilot leave offboard or GUIDED); a repeat within the stream counts (a late tick's)."""
    from fleet.drone.agent import SETPOINT_RATE_HZ

    period_ms = 1000.0 / SETPOINT_RATE_HZ
    out = np.full((arrivals_gps_s.shape[0], 5), np.nan)
    for row, arrivals, repeat_row in zip(out, arrivals_gps_s, np.zeros(arrivals_gps_s.shape, bool) if repeats is None else repeats):
        arrived = np.isfinite(arrivals)
        arrivals, repeat_row = arrivals[arrived], repeat_row[arrived]
        spacing_ms = 1000.0 * np.diff(arrivals)
        stream = np.cumsum(np.r_[0, spacing_ms >= 1000.0 * STREAM_GAP_S])  # stream number of each arrival
        last_new = {k: i for i, k in enumerate(stream) if not repeat_row[i]}  # each stream's last new setpoint
        in_loop = np.array([i <= last_new.get(k, -1) for i, k in enumerate(stream)], dtype=bool)
        spacing_ms = spacing_ms[(spacing_ms < 1000.0 * STREAM_GAP_S) & in_loop[1:]]
        if spacing_ms.size:
            row[:3] = np.percentile(spacing_ms, (50, 99, 100))
            row[3] = np.percentile(np.abs(spacing_ms - period_ms), 99)
            row[4] = 100.0 * np.mean(spacing_ms < BACK_TO_BACK_MS)
    return out


def clock_changes(records: list[dict]) -> list[tuple[str, float]]:
    """("pause" or "continue", GPS s) of each show clock change the station commanded, from its flight-log records."""
    start_gps_s = round(next(r["t_gps"] - r["t_show"] for r in records if r.get("t_show") is not None), 3)  # whole ms
    changes = (_CLOCK_CHANGE.search(r.get("text", "")) for r in records if r["kind"] == "event")
    return [(m.group(1), start_gps_s + float(m.group(2))) for m in changes if m]


def setpoint_delay_s(arrivals_gps_s: np.ndarray, instant_gps_s: float) -> np.ndarray:
    """(n,) seconds from ``instant_gps_s`` to each drone's first setpoint arriving at or after it (the first one
    its agent computed on the show clock as changed at that instant); NaN for a drone with none within STREAM_GAP_S."""
    later = np.where(arrivals_gps_s >= instant_gps_s, arrivals_gps_s, np.inf).min(axis=1, initial=np.inf) - instant_gps_s
    return np.where(later <= STREAM_GAP_S, later, np.nan)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (and its waited-for children) so far; NaN once it is gone."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")
