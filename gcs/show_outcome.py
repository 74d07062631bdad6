"""The outcome of a flown show, a part of :class:`gcs.workflow.ShowWorkflow`: who landed, the last known
position of every drone that did not, alerts, faults and RTK figures, into the workflow's result."""

from __future__ import annotations

import time

from fleet.stage import ShowStage
from fleet.state import DroneId
from gcs.monitor import MonitorSample, ShowMonitor


class ShowOutcome:
    """Fill the workflow's result once the monitor ends."""

    def _report_outcome(self, drones: list[DroneId], sample: MonitorSample, monitor: ShowMonitor) -> None:
        """Landed drones, a failure line with the last known position of every other one, alerts and RTK figures."""
        done = dict(zip(drones, sample.done & (sample.stage == ShowStage.LANDED)))
        self.result.landed = [d for d in drones if done[d]]
        up = [d for d in drones if not done[d]]
        now_s = time.monotonic()
        lost = {d for d, is_lost in zip(drones, sample.lost) if is_lost}
        for drone, position in zip(up, self.positions_of(up) if up else []):
            state = self.link.fleet[drone]
            stage = f"stage {ShowStage(state.stage).name}"
            self.result.last_known_m[str(drone)] = [round(float(v), 2) for v in position]
            self.result.fail(
                drone,
                f"not landed and disarmed ({'LOST, last ' + stage if drone in lost else stage}); last known position "
                f"x={position[0]:.1f} y={position[1]:.1f} z={position[2]:.1f} m (show frame), "
                f"lat {state.lat_deg:.7f} lon {state.lon_deg:.7f}, heard {state.link_age_s(now_s):.1f} s ago",
            )
        self.result.alerts = monitor.alerts
        self.result.faults = {str(d): fault for d, fault in monitor.faults.items()}
        self.result.rtk_fixed_fraction = monitor.rtk_fixed_fraction
        self.result.rtk_not_fixed_s = {str(d): round(s, 1) for d, s in zip(drones, monitor.rtk_not_fixed_s.tolist())}
        self.say(
            f"{len(self.result.landed)}/{len(drones)} landed and disarmed, {len(monitor.alerts)} alerts, "
            f"{monitor.rtk_not_fixed_s.sum():.1f} drone-seconds without RTK fixed, "
            f"station CPU {100 * self.result.monitor_cpu_fraction:.0f} % of a core while monitoring"
        )
