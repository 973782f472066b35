"""The driver's error codes (``FeedbackStatusDetail.error_code``, INTERFACE.md section 3) and their meaning."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

DRIVER_ERRORS: Mapping[int, str] = MappingProxyType({
    0: "disabled", 1: "disabled", 2: "motor disconnected", 3: "position jump", 4: "continuous high current",
    5: "excessive torque", 6: "ECU to ACU timeout", 7: "position limit exceeded", 8: "speed limit exceeded",
    9: "torque limit exceeded", 10: "overpressure", 11: "low pressure", 12: "overcurrent",
    13: "MOS overtemperature", 14: "winding overtemperature", 15: "communication loss", 16: "overload",
    17: "serial disconnected", 18: "device file present but silent", 19: "serial read/write failure",
    20: "feedback reception overflow",
})

DISABLED_CODES: frozenset[int] = frozenset({0, 1})  # "disabled": a motor not (yet) enabled, not a fault


def disabled(errors: Mapping[str, int]) -> dict[str, int]:
    """The entries of a driver status that mean "disabled" (joint name → code)."""
    return {joint: code for joint, code in errors.items() if code in DISABLED_CODES}


def faults(errors: Mapping[str, int]) -> dict[str, int]:
    """The entries of a driver status that are faults (every code but "disabled")."""
    return {joint: code for joint, code in errors.items() if code not in DISABLED_CODES}
