"""The parameter table of one simulated drone: the show parameters of ``fleet.mavlink.params``."""

from __future__ import annotations

from fleet.mavlink import params as P


VOLATILE = (P.SHOW_AUTH, P.SHOW_START_S, P.SHOW_START_MS, P.SHOW_T0_S, P.SHOW_T0_MS)
"""Cleared by a reboot; the others persist (``SHOW_CRC``/``SHOW_ID`` describe the kept show file)."""


class ParamTable:
    """Values by name in a fixed order (the PARAM_VALUE index); read-only ones change only via ``put``."""

    def __init__(self) -> None:
        self.specs = list(P.SHOW_PARAMS.values())
        self._index = {spec.name: i for i, spec in enumerate(self.specs)}
        self.values: dict[str, int | float] = {spec.name: spec.default for spec in self.specs}
        self.written: set[str] = set()  # names the ground station has set (volatile ones: since boot)

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, name: str) -> int | float:
        return self.values[name]

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def spec_at(self, index: int) -> P.ParamSpec | None:
        return self.specs[index] if 0 <= index < len(self.specs) else None

    def spec(self, name: str) -> P.ParamSpec | None:
        index = self._index.get(name)
        return None if index is None else self.specs[index]

    def write(self, name: str, value: int | float, param_type: int) -> bool:
        """A ground-station write; False (value unchanged) when read-only, unknown or of the wrong type."""
        spec = self.spec(name)
        if spec is None or spec.read_only or param_type != spec.param_type:
            return False
        self.values[name] = value
        self.written.add(name)
        return True

    def put(self, name: str, value: int | float) -> None:
        """A write by the drone itself (read-only parameters included)."""
        self.values[name] = value

    def reboot(self) -> None:
        """Back to the boot values of the ``VOLATILE`` parameters, as if never written."""
        for name in VOLATILE:
            self.values[name] = self.spec(name).default
            self.written.discard(name)

    def start_time_gps_s(self) -> float | None:
        """The GPS start time (s) once SHOW_START_S and SHOW_START_MS are written and SHOW_START_S > 0."""
        if not {P.SHOW_START_S, P.SHOW_START_MS} <= self.written:
            return None
        try:
            return P.params_to_gps_start(int(self.values[P.SHOW_START_S]), int(self.values[P.SHOW_START_MS]))
        except ValueError:
            return None
