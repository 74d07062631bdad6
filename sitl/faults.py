"""Fault plans for the simulated fleet, from YAML or built in code.

A plan has fleet-wide faults (key ``fleet``) and per-drone overrides (key ``drones``, by
0-based drone index); a drone's faults are the fleet-wide ones with its own keys laid over
them. Times are seconds since the fleet started. See ``config/faults.example.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


from planner.errors import InputError
from planner.yaml_input import read_yaml


class FaultConfigError(InputError):
    """A fault file or dictionary that cannot be used; the message names the key."""


@dataclass(frozen=True)
class LinkFaults:
    """Datagram faults; probabilities are per datagram, 0..1."""

    loss_up: float = 0.0  # ground -> drone datagrams dropped
    loss_down: float = 0.0  # drone -> ground datagrams dropped
    latency_s: float = 0.0  # added to every datagram, both directions
    jitter_s: float = 0.0  # extra uniform 0..jitter_s delay
    duplicate: float = 0.0
    reorder: float = 0.0  # held back and sent after the next datagram
    corrupt: float = 0.0  # one random byte flipped

    @property
    def active(self) -> bool:
        return any(getattr(self, name) > 0.0 for name in self.__dataclass_fields__)


@dataclass(frozen=True)
class RtkOutage:
    """Corrections are lost for ``duration_s`` from ``start_s``."""

    start_s: float
    duration_s: float

    def covers(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s


@dataclass(frozen=True)
class DroneFaults:
    """Every fault one drone suffers."""

    link: LinkFaults = LinkFaults()
    clock_offset_s: float = 0.0
    rtk_outages: tuple[RtkOutage, ...] = ()
    battery_drain_pct_per_min: float = 0.0  # on top of the normal drain
    die_at_s: float | None = None  # stops answering and falls
    motor_failure_at_s: float | None = None  # keeps talking, falls, reports ERROR
    reboot_at_s: float | None = None  # reboots as on MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (246), armed or not
    reboot_s: float = 2.0  # how long any reboot (fault or command) keeps the drone silent

    def rtk_outage_at(self, t_s: float) -> bool:
        return any(outage.covers(t_s) for outage in self.rtk_outages)


@dataclass(frozen=True)
class FaultPlan:
    """Fleet-wide faults and per-drone overrides, kept as validated raw dictionaries."""

    fleet: dict[str, Any] = field(default_factory=dict)
    drones: dict[int, dict[str, Any]] = field(default_factory=dict)

    def for_drone(self, index: int) -> DroneFaults:
        merged = dict(self.fleet)
        own = self.drones.get(index, {})
        for key, value in own.items():
            if key == "link":
                merged["link"] = {**merged.get("link", {}), **value}
            else:
                merged[key] = value
        return _drone_faults(merged, "merged")


def load_faults(path: str | Path) -> FaultPlan:
    """Read and validate a fault YAML file."""
    path = Path(path)
    return faults_from_dict(read_yaml(path, FaultConfigError) or {}, str(path))


def faults_from_dict(data: Any, source: str = "faults") -> FaultPlan:
    """Validate a fault dictionary (as in the YAML file); errors name ``source`` and the key."""
    if not isinstance(data, dict):
        raise FaultConfigError(f"{source}: top level must be a mapping with keys fleet, drones")
    _reject_unknown(data, {"fleet", "drones"}, source, "")
    fleet = data.get("fleet") or {}
    _drone_faults(fleet, source, "fleet")
    drones: dict[int, dict[str, Any]] = {}
    raw_drones = data.get("drones") or {}
    if not isinstance(raw_drones, dict):
        raise FaultConfigError(f"{source}: drones: must map drone index to faults")
    for key, value in raw_drones.items():
        if not isinstance(key, int) or key < 0:
            raise FaultConfigError(f"{source}: drones.{key}: drone index must be an integer >= 0")
        _drone_faults(value or {}, source, f"drones.{key}")
        drones[key] = value or {}
    return FaultPlan(fleet=fleet, drones=drones)


_DRONE_KEYS = {
    "link", "clock_offset_s", "rtk_outages", "battery_drain_pct_per_min", "die_at_s", "motor_failure_at_s", "reboot_at_s", "reboot_s",
}  # fmt: skip


def _drone_faults(raw: Any, source: str, where: str = "") -> DroneFaults:
    if not isinstance(raw, dict):
        raise FaultConfigError(f"{source}: {where}: must be a mapping")
    _reject_unknown(raw, _DRONE_KEYS, source, where)
    link_raw = raw.get("link") or {}
    if not isinstance(link_raw, dict):
        raise FaultConfigError(f"{source}: {where}.link: must be a mapping")
    _reject_unknown(link_raw, set(LinkFaults.__dataclass_fields__), source, f"{where}.link")
    link_values = {}
    for name, value in link_raw.items():
        upper = None if name.endswith("_s") else 1.0
        link_values[name] = _number(value, source, f"{where}.link.{name}", upper=upper)
    outages = []
    raw_outages = raw.get("rtk_outages") or []
    if not isinstance(raw_outages, list):
        raise FaultConfigError(f"{source}: {where}.rtk_outages: must be a list of {{start_s, duration_s}}")
    for i, item in enumerate(raw_outages):
        key = f"{where}.rtk_outages[{i}]"
        if not isinstance(item, dict):
            raise FaultConfigError(f"{source}: {key}: must be a mapping with start_s, duration_s")
        _reject_unknown(item, {"start_s", "duration_s"}, source, key)
        outages.append(RtkOutage(*(_number(item.get(k), source, f"{key}.{k}") for k in ("start_s", "duration_s"))))
    optional = {
        k: (None if raw.get(k) is None else _number(raw[k], source, f"{where}.{k}"))
        for k in ("die_at_s", "motor_failure_at_s", "reboot_at_s")
    }
    return DroneFaults(
        link=LinkFaults(**link_values),
        clock_offset_s=_number(raw.get("clock_offset_s", 0.0), source, f"{where}.clock_offset_s", lower=None),
        rtk_outages=tuple(outages),
        battery_drain_pct_per_min=_number(raw.get("battery_drain_pct_per_min", 0.0), source, f"{where}.battery_drain_pct_per_min"),
        reboot_s=_number(raw.get("reboot_s", DroneFaults.reboot_s), source, f"{where}.reboot_s"),
        **optional,
    )


def _reject_unknown(raw: dict, allowed: set[str], source: str, where: str) -> None:
    for key in raw:
        if key not in allowed:
            prefix = f"{where}." if where else ""
            raise FaultConfigError(f"{source}: {prefix}{key}: unknown key (expected one of {', '.join(sorted(allowed))})")


def _number(value: Any, source: str, key: str, lower: float | None = 0.0, upper: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FaultConfigError(f"{source}: {key}: must be a number, got {value!r}")
    if (lower is not None and value < lower) or (upper is not None and value > upper):
        raise FaultConfigError(f"{source}: {key}: {value} is outside {lower}..{upper if upper is not None else 'inf'}")
    return float(value)
