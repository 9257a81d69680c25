"""The condition (legdrop/condition, std_msgs/String holding a JSON object)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from legdrop_daq.contract.errors import ConditionError

DROP_MODES = ("free", "slow")
_CONDITION_KEYS = ("setup", "orifice", "drop", "height_m", "mass_kg")


@dataclass(frozen=True)
class Condition:
    """The experimental condition of the drops that follow.

    - setup: label of the leg set-up (e.g. "spring_only", "hydraulic_1214H");
    - orifice: damper orifice setting, or None for no damper / not applicable;
    - drop: "free" (released from a height) or "slow" (lowered by hand);
    - height_m: foot clearance at release in metres (required for free drops,
      may be None for slow drops);
    - mass_kg: drop mass in kilograms.
    """

    setup: str
    drop: str
    mass_kg: float
    height_m: float | None = None
    orifice: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.setup, str) or not self.setup.strip():
            raise ConditionError(f"condition: setup must be a non-empty string, got {self.setup!r}")
        if self.setup != self.setup.strip():
            raise ConditionError(
                f"condition: setup {self.setup!r} has leading or trailing white space"
            )
        if self.drop not in DROP_MODES:
            raise ConditionError(
                f"condition: drop must be one of {', '.join(map(repr, DROP_MODES))},"
                f" got {self.drop!r}"
            )
        mass = _number("mass_kg", self.mass_kg)
        if mass <= 0.0:
            raise ConditionError(f"condition: mass_kg must be > 0, got {self.mass_kg!r}")
        object.__setattr__(self, "mass_kg", mass)
        if self.height_m is None:
            if self.drop == "free":
                raise ConditionError("condition: a free drop needs height_m (the release height)")
        else:
            height = _number("height_m", self.height_m)
            if height < 0.0:
                raise ConditionError(f"condition: height_m must be >= 0, got {self.height_m!r}")
            object.__setattr__(self, "height_m", height)
        orifice = self.orifice
        scalar = orifice is None or isinstance(orifice, (str, int, float))
        if isinstance(orifice, bool) or not scalar:
            raise ConditionError(
                f"condition: orifice must be a string, a number or null, got {orifice!r}"
            )
        if isinstance(orifice, (int, float)):
            orifice = json.dumps(orifice)
        if isinstance(orifice, str):
            orifice = orifice.strip() or None
        object.__setattr__(self, "orifice", orifice)

    def to_dict(self) -> dict[str, Any]:
        return {key: getattr(self, key) for key in _CONDITION_KEYS}

    def to_json(self) -> str:
        """The canonical JSON text (sorted keys) published on legdrop/condition."""
        return json.dumps(self.to_dict(), sort_keys=True)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConditionError(f"condition: {key} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConditionError(f"condition: {key} must be finite, got {value!r}")
    return number


def parse_condition(text: str | bytes) -> Condition:
    """The :class:`Condition` of a legdrop/condition JSON text.

    Raises :class:`ConditionError` with a one-line reason when the text is
    not JSON, not an object, misses a required key, has an unknown key (a
    typo such as "height" must not pass silently) or a value out of range.
    """
    try:
        obj = json.loads(text)
    except (ValueError, TypeError) as exc:
        raise ConditionError(f"condition is not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ConditionError(f"condition must be a JSON object, got {type(obj).__name__}")
    unknown = sorted(set(obj) - set(_CONDITION_KEYS))
    if unknown:
        raise ConditionError(
            f"condition has unknown key(s) {', '.join(map(repr, unknown))};"
            f" known keys are {', '.join(_CONDITION_KEYS)}"
        )
    missing = [key for key in ("setup", "drop", "mass_kg") if key not in obj]
    if missing:
        raise ConditionError(f"condition misses key(s) {', '.join(map(repr, missing))}")
    return Condition(
        setup=obj["setup"],
        drop=obj["drop"],
        mass_kg=obj["mass_kg"],
        height_m=obj.get("height_m"),
        orifice=obj.get("orifice"),
    )
