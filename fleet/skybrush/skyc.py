"""The Skybrush compiled show (``.skyc``): a ZIP whose ``show.json`` describes the whole show.

``show.json`` (version 1): ``environment`` (``type`` outdoor; ``location``: ``origin`` [longitude,
latitude, altitude] and ``orientation``, the X axis in degrees clockwise from north), ``meta``
(``title``), and ``swarm.drones[]``, each ``{"type": "generic", "settings": {...}}`` with ``home``
and ``landAt`` ([x, y, z] m), ``trajectory`` (``version`` 1, ``points``: [t_s, [x, y, z], [control
points]] keypoints, where a keypoint's 0, 1 or 2 control points shape the segment that ends there;
``takeoffTime`` s shifts them all) and ``lights`` (``version`` 1, ``data``: the light bytecode in
base64). Any value may be a ``{"$ref": "path/in/zip.json#"}``. Frame: Skybrush's (X forward, Y
left, Z up), metres.
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import zipfile
from pathlib import PurePath

import numpy as np

from fleet.skybrush import convert, lights
from fleet.skybrush.bezier import Path
from fleet.skybrush.skyb import SkybError

QUANTUM_M = 0.0001
"""Coordinates are written in metres with four decimals: at a millimetre, the rounding alone moves a
short segment's end acceleration by tenths of m/s^2, which 25 Hz finite differences see as jerk."""


def encode(name: str, positions: np.ndarray, colors: np.ndarray, dt: float, origin, heading_deg: float) -> bytes:
    """The ``.skyc`` of a planned show: ``positions`` (steps, n, 3) m in droneshow's show frame,
    ``colors`` (steps, n, 3) uint8 every ``dt`` s; ``origin`` (lat_deg, lon_deg, alt_m)."""
    drones = []
    for k in range(positions.shape[1]):
        positions_sb = convert.to_skybrush(positions[:, k])
        segments = convert.fit_path(positions_sb, dt, QUANTUM_M)
        start = segments[0].points[0] if segments else np.rint(positions_sb[0] / QUANTUM_M).astype(np.int64)
        points = [[0.0, _metres(start), []]]
        t_ms = 0
        for segment in segments:
            t_ms += int(round(segment.samples * dt * 1000))
            points.append([t_ms / 1000.0, _metres(segment.points[-1]), [_metres(p) for p in segment.points[1:-1]]])
        drones.append(
            {
                "type": "generic",
                "settings": {
                    "name": f"drone_{k:04d}",
                    "home": _metres(np.rint(positions_sb[0] / QUANTUM_M)),
                    "landAt": _metres(np.rint(positions_sb[-1] / QUANTUM_M)),
                    "trajectory": {"version": 1, "points": points, "takeoffTime": 0.0},
                    "lights": {"version": 1, "data": base64.b64encode(lights.encode(colors[:, k], dt)).decode("ascii")},
                },
            }
        )
    show = {
        "version": 1,
        "environment": {"type": "outdoor", "location": {"origin": [origin[1], origin[0], origin[2]], "orientation": heading_deg}},
        "meta": {"title": name},
        "swarm": {"drones": drones},
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("show.json", json.dumps(show, separators=(",", ":")))
    return buffer.getvalue()


def _metres(quanta) -> list[float]:
    return [round(float(v) * QUANTUM_M, 4) for v in quanta]


# ---------------------------------------------------------------- reading


def decode(data: bytes, name: str) -> convert.ForeignShow:
    """Read a ``.skyc``; :class:`SkybError` names ``name`` and what is wrong."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        archive.testzip()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError) as exc:
        raise SkybError(f"{name}: not a readable ZIP archive ({exc})") from None
    with archive:
        show = _resolve(archive, _load_json(archive, "show.json", name), name, 0)
    if not isinstance(show, dict) or show.get("version") != 1:
        version = show.get("version") if isinstance(show, dict) else None
        raise SkybError(f"{name}: show.json: unknown version {version!r} (known: 1)")
    drones = _get(show, ("swarm", "drones"), list, name)
    if not drones:
        raise SkybError(f"{name}: show.json: swarm.drones is empty")
    paths, programs = [], []
    for k, drone in enumerate(drones):
        where = f"swarm.drones[{k}].settings"
        settings = _get(drone, ("settings",), dict, name, f"swarm.drones[{k}]")
        paths.append(_trajectory(_get(settings, ("trajectory",), dict, name, where), name, f"{where}.trajectory"))
        programs.append(_lights(settings.get("lights"), name, f"{where}.lights"))
    meta = show.get("meta") if isinstance(show.get("meta"), dict) else {}
    result = convert.ForeignShow(name=str(meta.get("title") or PurePath(name).stem), paths=paths, programs=programs)
    location = show.get("environment", {}).get("location") if isinstance(show.get("environment"), dict) else None
    if isinstance(location, dict) and isinstance(location.get("origin"), list) and len(location["origin"]) >= 2:
        lon, lat, *alt = location["origin"]
        if not all(isinstance(v, (int, float)) for v in (lon, lat, *alt)):
            raise SkybError(f"{name}: show.json: environment.location.origin must be [longitude, latitude, altitude]")
        result.origin = (float(lat), float(lon), float(alt[0]) if alt else 0.0)
        result.heading_deg = float(location.get("orientation", 0.0))
    return result


def _load_json(archive: zipfile.ZipFile, member: str, name: str):
    try:
        return json.loads(archive.read(member))
    except KeyError:
        raise SkybError(f"{name}: no {member} in the archive") from None
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise SkybError(f"{name}: {member}: unreadable ({exc})") from None


def _resolve(archive: zipfile.ZipFile, value, name: str, depth: int):
    """``value`` with every ``{"$ref": "member#"}`` replaced by that member's JSON."""
    if depth > 16:
        raise SkybError(f"{name}: $ref nested too deep")
    if isinstance(value, dict):
        if set(value) == {"$ref"} and isinstance(value["$ref"], str):
            member = value["$ref"].split("#", 1)[0].removeprefix("./")
            return _resolve(archive, _load_json(archive, member, name), name, depth + 1)
        return {k: _resolve(archive, v, name, depth) for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(archive, v, name, depth) for v in value]
    return value


def _get(value, keys, kind, name: str, where: str = ""):
    for key in keys:
        where = f"{where}.{key}" if where else key
        if not isinstance(value, dict) or key not in value:
            raise SkybError(f"{name}: show.json: {where}: missing")
        value = value[key]
    if not isinstance(value, kind):
        raise SkybError(f"{name}: show.json: {where}: must be a {kind.__name__}")
    return value


def _point(value, name: str, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise SkybError(f"{name}: show.json: {where}: must be [x, y, z] in metres, got {value!r}")
    return np.asarray(value, dtype=np.float64)


def _trajectory(spec: dict, name: str, where: str) -> Path:
    """The keypoints as a :class:`Path` on the show's clock (takeoffTime added), Skybrush frame."""
    if spec.get("version") != 1:
        raise SkybError(f"{name}: show.json: {where}.version: unknown version {spec.get('version')!r} (known: 1)")
    points = _get(spec, ("points",), list, name, where)
    if not points:
        raise SkybError(f"{name}: show.json: {where}.points is empty")
    offset = spec.get("takeoffTime", 0.0)
    if not isinstance(offset, (int, float)):
        raise SkybError(f"{name}: show.json: {where}.takeoffTime: must be a number of seconds")
    parsed = []
    for i, keypoint in enumerate(points):
        if not isinstance(keypoint, list) or len(keypoint) not in (2, 3) or not isinstance(keypoint[0], (int, float)):
            raise SkybError(f"{name}: show.json: {where}.points[{i}]: must be [t, [x, y, z], [control points]]")
        controls = keypoint[2] if len(keypoint) == 3 else []
        if not isinstance(controls, list) or len(controls) > 2:
            raise SkybError(f"{name}: show.json: {where}.points[{i}]: at most 2 control points (cubic), got {controls!r}")
        parsed.append(
            (float(keypoint[0]) + float(offset), _point(keypoint[1], name, f"{where}.points[{i}][1]"),
             [_point(c, name, f"{where}.points[{i}][2]") for c in controls])
        )
    first_t, start, _ = parsed[0]
    segments = [(first_t, [np.array([start[a]]) for a in range(3)])] if first_t > 0 else []
    if first_t < 0:
        raise SkybError(f"{name}: show.json: {where}: starts at {first_t} s, before the show")
    for i, ((t0, p0, _), (t1, p1, controls)) in enumerate(zip(parsed, parsed[1:]), start=1):
        if t1 < t0:
            raise SkybError(f"{name}: show.json: {where}.points[{i}]: time {t1} s goes back from {t0} s")
        control = np.array([p0, *controls, p1])
        segments.append((t1 - t0, [control[:, a] for a in range(3)]))
    return Path.from_bezier(start, segments)


def _lights(spec, name: str, where: str) -> bytes | None:
    if spec is None:
        return None
    if not isinstance(spec, dict) or spec.get("version") != 1 or not isinstance(spec.get("data"), str):
        raise SkybError(f"{name}: show.json: {where}: must be {{'version': 1, 'data': base64}}")
    try:
        return base64.b64decode(spec["data"], validate=True)
    except (binascii.Error, ValueError):
        raise SkybError(f"{name}: show.json: {where}.data: not base64") from None
