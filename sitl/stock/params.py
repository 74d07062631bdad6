"""A stock autopilot's parameter table, encoded as that autopilot encodes it on the wire.

PX4 carries integer parameters byte-wise in PARAM_VALUE's float field
(``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``); ArduPilot casts them to float
(``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST``). MAVSDK picks the encoding from the
autopilot type in the HEARTBEAT, so each model must use its autopilot's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fleet.mavlink import params as P
from fleet.mavlink.codec import MAVLinkMessage, MavCodec, mavlink2


@dataclass(frozen=True)
class StockParam:
    """One parameter: its MAV_PARAM_TYPE, its default and the range a write must fall in."""

    name: str
    param_type: int
    default: float
    minimum: float = -math.inf
    maximum: float = math.inf


class StockParams:
    """Values of ``specs`` by name; ``bytewise`` picks PX4's encoding, else ArduPilot's C cast."""

    def __init__(self, specs: tuple[StockParam, ...], bytewise: bool) -> None:
        self.specs = specs
        self.bytewise = bytewise
        self._index = {spec.name: i for i, spec in enumerate(specs)}
        self.values: dict[str, float] = {spec.name: spec.default for spec in specs}

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def write(self, name: str, value: float) -> bool:
        """Set ``name`` if ``value`` is finite and in range; False (unchanged) otherwise."""
        spec = self.specs[self._index[name]]
        if not math.isfinite(value) or not spec.minimum <= value <= spec.maximum:
            return False
        self.values[name] = float(value) if spec.param_type == P.REAL32 else float(round(value))
        return True

    def encode_value(self, codec: MavCodec, index: int) -> bytes:
        """The PARAM_VALUE frame of parameter ``index``."""
        spec = self.specs[index]
        value = self.values[spec.name]
        if self.bytewise:
            typed = value if spec.param_type == P.REAL32 else int(value)
            return P.encode_param_value(codec, spec.name, typed, spec.param_type, len(self.specs), index)
        message = mavlink2.MAVLink_param_value_message(P.param_id_bytes(spec.name), value, spec.param_type, len(self.specs), index)
        return codec.encode(message)

    def decode_set(self, message: MAVLinkMessage) -> tuple[str, float]:
        """(name, value) of a PARAM_SET in this table's encoding; ValueError for an unknown encoding."""
        if self.bytewise:
            name, value, _type = P.decode_param(message)
            return name, float(value)
        name = message.param_id if isinstance(message.param_id, str) else message.param_id.decode("ascii", "replace")
        return name, float(message.param_value)
