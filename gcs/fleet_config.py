"""The fleet file (``config/fleet.example.yaml``): link endpoints, drone identities, signing key,
the optional ``mqtt:`` broker (whose operator commands are HMAC-checked with the signing key), and
the optional ``stations:`` of a show flown by several stations (they agree through that broker).

Validated once at load time; every error names the file and the key. Defaults are loopback.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


from fleet.mavlink.signing import SigningKeyError, load_key
from fleet.state import DroneId
from gcs.mqtt import BrokerConfig, broker_config_from_dict
from gcs.stations import StationsConfig, stations_config_from_dict
from planner.errors import InputError
from planner.yaml_input import read_yaml


FIRMWARES = ("droneshow", "skybrush")


class FleetConfigError(InputError):
    """A bad fleet file; the message names the file and the key."""


@dataclass(frozen=True)
class FleetConfig:
    """bind/broadcast: (host, port); drones: configured drone → slot, or None to map by position."""

    bind: tuple[str, int] = ("127.0.0.1", 14550)
    broadcast: tuple[str, int] | None = None
    signing_key: bytes | None = None
    drones: dict[DroneId, int] | None = None
    expected_drones: int | None = None
    discover_timeout_s: float = 20.0
    rtk_source: str | None = None
    mqtt: BrokerConfig | None = None
    stations: StationsConfig | None = None
    firmware: str = "droneshow"
    """The show firmware the drones run: droneshow's, or "skybrush" (``gcs.skybrush``)."""


def _endpoint(value, where: str) -> tuple[str, int]:
    if not isinstance(value, str) or value.count(":") != 1:
        raise FleetConfigError(f"{where}: expected HOST:PORT, got {value!r}")
    host, port = value.split(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise FleetConfigError(f"{where}: expected HOST:PORT with a port 0..65535, got {value!r}")
    return host, int(port)


def load_fleet_config(path: str | Path) -> FleetConfig:
    """Read and validate a fleet YAML file."""
    path = Path(path)
    raw = read_yaml(path, FleetConfigError) or {}
    if not isinstance(raw, dict):
        raise FleetConfigError(f"{path}: expected a mapping at the top level")
    known = {"bind", "broadcast", "signing_key_file", "drones", "expected_drones", "discover_timeout_s", "rtk_source", "mqtt",
             "stations", "firmware"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise FleetConfigError(f"{path}: {unknown[0]}: unknown key")
    bind = _endpoint(raw["bind"], f"{path}: bind") if "bind" in raw else FleetConfig.bind
    broadcast = _endpoint(raw["broadcast"], f"{path}: broadcast") if raw.get("broadcast") else None
    key = None
    if raw.get("signing_key_file"):
        key_path = (path.parent / str(raw["signing_key_file"])).resolve()
        try:
            key = load_key(key_path)  # refuses a key that group or others may read
        except SigningKeyError as exc:
            raise FleetConfigError(f"{path}: signing_key_file: {exc}") from None
    drones = _drones(raw.get("drones"), path) if raw.get("drones") is not None else None
    expected = raw.get("expected_drones", len(drones) if drones else None)
    if expected is not None and (isinstance(expected, bool) or not isinstance(expected, int) or expected < 1):
        raise FleetConfigError(f"{path}: expected_drones: must be a positive integer, got {expected!r}")
    timeout = raw.get("discover_timeout_s", FleetConfig.discover_timeout_s)
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0 < timeout <= 600:
        raise FleetConfigError(f"{path}: discover_timeout_s: must be seconds in (0, 600], got {timeout!r}")
    source = raw.get("rtk_source")
    if source is not None and not isinstance(source, str):
        raise FleetConfigError(f"{path}: rtk_source: expected a source string, got {source!r}")
    mqtt = broker_config_from_dict(raw["mqtt"], f"{path}: mqtt") if raw.get("mqtt") is not None else None
    if mqtt is not None and key is None:
        raise FleetConfigError(f"{path}: mqtt: needs signing_key_file (its key checks the operator commands)")
    stations = stations_config_from_dict(raw["stations"], f"{path}: stations") if raw.get("stations") is not None else None
    if stations is not None and mqtt is None:
        raise FleetConfigError(f"{path}: stations: needs the mqtt: broker (the stations agree through it)")
    firmware = raw.get("firmware", FleetConfig.firmware)
    if firmware not in FIRMWARES:
        raise FleetConfigError(f"{path}: firmware: must be one of {', '.join(FIRMWARES)}, got {firmware!r}")
    return FleetConfig(bind, broadcast, key, drones, expected, float(timeout), source, mqtt, stations, firmware)


def _drones(entries, path: Path) -> dict[DroneId, int]:
    if not isinstance(entries, list):
        raise FleetConfigError(f"{path}: drones: expected a list of {{slot, endpoint, sysid}}")
    out: dict[DroneId, int] = {}
    for i, entry in enumerate(entries):
        where = f"{path}: drones[{i}]"
        if not isinstance(entry, dict) or set(entry) != {"slot", "endpoint", "sysid"}:
            raise FleetConfigError(f"{where}: expected exactly the keys slot, endpoint, sysid")
        host, port = _endpoint(entry["endpoint"], f"{where}.endpoint")
        sysid, slot = entry["sysid"], entry["slot"]
        if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 254:
            raise FleetConfigError(f"{where}.sysid: must be 1..254, got {sysid!r}")
        if isinstance(slot, bool) or not isinstance(slot, int) or slot < 0:
            raise FleetConfigError(f"{where}.slot: must be a non-negative integer, got {slot!r}")
        drone = DroneId(host, port, sysid)
        if drone in out:
            raise FleetConfigError(f"{where}: drone {drone} listed twice")
        if slot in out.values():
            raise FleetConfigError(f"{where}.slot: slot {slot} given to two drones")
        out[drone] = slot
    return out
