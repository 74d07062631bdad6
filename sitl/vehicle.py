"""One simulated drone: the drone-side endpoint (``fleet.drone.endpoint``) on a simulated autopilot.

What is simulated lives here and in ``sitl.autopilot``: the fault plan (dying, a motor failure, a
reboot, an RTK outage, a draining battery), the link faults of its ``LinkShaper``, and the silence of
a drone that is dead or rebooting.
"""

from __future__ import annotations

import logging

from fleet.drone.endpoint import Address, DroneEndpoint
from sitl.autopilot import SimAutopilot
from sitl.faults import DroneFaults
from sitl.link_shaper import LinkShaper

log = logging.getLogger(__name__)


class SimVehicle(DroneEndpoint):
    """Row ``index`` of a simulated fleet (``sitl.world.World``), drone ``number`` of the show (default ``index``)."""

    def __init__(
        self, index: int, world, gcs: Address, faults: DroneFaults = DroneFaults(), signing_key: bytes | None = None,
        number: int | None = None,
    ) -> None:  # fmt: skip
        autopilot = SimAutopilot(index, world, faults.clock_offset_s, faults.battery_drain_pct_per_min)
        super().__init__(autopilot, index if number is None else number, gcs, world.scheduler, index, signing_key)
        self.index = index  # row in the fleet's arrays
        self.world = world
        self.faults = faults
        self.shaper = LinkShaper(faults.link, seed=self.number)
        self.alive = True
        self.back_at_s = 0.0  # loop time at which a reboot ends (the drone is silent until then)
        self._fault_reboot_done_at_s: float | None = None  # the fault plan's reboot_at_s, once done

    @property
    def gnss(self):
        """The simulated GNSS receiver (``sitl.gnss.GnssReceiver``)."""
        return self.autopilot.gnss

    @property
    def battery_pct(self) -> float:
        return self.autopilot.battery_pct

    @battery_pct.setter
    def battery_pct(self, value: float) -> None:
        """The simulated battery can be set, e.g. near its failsafe level."""
        self.autopilot.battery_pct = value

    @property
    def booting(self) -> bool:
        """Rebooting: it neither hears nor sends anything."""
        return self.now() < self.back_at_s

    @property
    def silent(self) -> bool:
        return not self.alive or self.booting

    # ---- faults --------------------------------------------------------------------------------
    def advance(self, true_gps_s: float, sim_time_s: float, dt_s: float) -> None:
        """One physics step of ``dt_s`` seconds: the fault plan, the autopilot, then the core (new setpoints)."""
        if not self.alive:
            return
        f = self.faults
        if f.die_at_s is not None and sim_time_s >= f.die_at_s:
            self.die()
            return
        if f.motor_failure_at_s is not None and sim_time_s >= f.motor_failure_at_s and not self.motor_failed:
            self.fail_motor()
        if f.reboot_at_s is not None and sim_time_s >= f.reboot_at_s and self._fault_reboot_done_at_s != f.reboot_at_s:
            self._fault_reboot_done_at_s = f.reboot_at_s
            self.reboot()
        self.autopilot.update(true_gps_s, dt_s)
        if self.autopilot.battery_pct <= 0.0 and self.airborne and not self.motor_failed:
            self.fail_motor()
        self.tick(self.autopilot.gnss.gps_time(true_gps_s))

    def die(self) -> None:
        """The drone stops answering and falls."""
        self.alive = False
        self.autopilot.stop_motors()

    def fail_motor(self) -> None:
        """A motor fails: the drone falls, keeps talking and reports ERROR."""
        super().fail_motor()
        self.autopilot.stop_motors()

    def on_touchdown(self) -> None:
        if not self.alive:
            self.armed = False
            return
        super().on_touchdown()

    def reboot(self) -> None:
        """Silent for ``faults.reboot_s``, then booted (``DroneEndpoint.reboot``). In the air the motors stop: it falls."""
        log.warning("drone %d %s: rebooting for %.1f s", self.number, self.stage.name, self.faults.reboot_s)
        self.back_at_s = self.now() + self.faults.reboot_s
        super().reboot(silent_for_s=self.faults.reboot_s)

    # ---- link faults ---------------------------------------------------------------------------
    def datagram_received(self, data: bytes, addr: Address) -> None:
        if not self.silent:
            self.shaper.incoming(data, lambda d: self._handle_datagram(d, addr))

    def _transmit(self, frame: bytes, address: Address) -> None:
        if self.shaper.active:
            self.shaper.outgoing(frame, lambda d: self._send_late(d, address))
        else:
            self.transport.sendto(frame, address)

    def _send_late(self, data: bytes, address: Address) -> None:
        if not self.transport.is_closing():  # a delayed datagram may outlive the fleet
            self.transport.sendto(data, address)

    def _on_rtcm(self, m, addr: Address) -> None:
        if not self.faults.rtk_outage_at(self.world.sim_time_s()):
            super()._on_rtcm(m, addr)
