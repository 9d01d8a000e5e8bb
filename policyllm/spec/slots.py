"""The MPC's slots: the cost weights and bounds a parameter of the space can feed.

A parameter space binds each of its parameters to one slot (``slot: speed_upper`` in the YAML);
the MPC builds its parameter vector, and the guard's feasibility model its constraints, from
these bindings only, so a parameter can be named anything. A space that drives the MPC binds
every slot exactly once (:func:`binding_problems`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

__all__ = ["SlotName", "SlotSpec", "SLOTS", "SLOT_NAMES", "binding_problems"]

SlotName = Literal[
    "speed_weight",
    "lateral_weight",
    "heading_weight",
    "accel_weight",
    "steer_rate_weight",
    "lateral_accel_upper",
    "accel_lower",
    "accel_upper",
    "speed_lower",
    "speed_upper",
    "wall_margin",
]
SLOT_NAMES: tuple[str, ...] = get_args(SlotName)


@dataclass(frozen=True)
class SlotSpec:
    """One MPC input a parameter may feed: its role, unit and meaning."""

    name: str
    kind: Literal["weight", "bound"]
    unit: str
    meaning: str


SLOTS: dict[str, SlotSpec] = {
    s.name: s
    for s in (
        SlotSpec("speed_weight", "weight", "-", "cost weight on (v - v_ref)^2"),
        SlotSpec("lateral_weight", "weight", "-", "cost weight on the offset n^2 to the line"),
        SlotSpec("heading_weight", "weight", "-", "cost weight on the heading error dphi^2"),
        SlotSpec("accel_weight", "weight", "-", "cost weight on the acceleration a^2"),
        SlotSpec("steer_rate_weight", "weight", "-", "cost weight on the steering rate^2"),
        SlotSpec("lateral_accel_upper", "bound", "m/s^2", "largest |v^2 tan(delta) / L|"),
        SlotSpec("accel_lower", "bound", "m/s^2", "lowest acceleration (strongest braking)"),
        SlotSpec("accel_upper", "bound", "m/s^2", "highest acceleration"),
        SlotSpec("speed_lower", "bound", "m/s", "lowest speed (negative: reversing allowed)"),
        SlotSpec("speed_upper", "bound", "m/s", "highest speed"),
        SlotSpec("wall_margin", "bound", "m", "distance the plan keeps from each wall"),
    )
}
assert tuple(SLOTS) == SLOT_NAMES


def binding_problems(bindings: dict[str, list[str]], unbound: list[str]) -> list[tuple[str, str]]:
    """(parameter or "", message) for every broken binding.

    ``bindings`` maps each slot to the parameters that feed it; ``unbound`` lists the
    parameters that feed no slot.
    """
    out: list[tuple[str, str]] = []
    for name in unbound:
        out.append((name, f"parameter {name!r} feeds no MPC slot, so the MPC would ignore it; "
                          f"add `slot:` with one of {', '.join(SLOT_NAMES)}"))
    for slot in SLOT_NAMES:
        feeders = bindings.get(slot, [])
        if not feeders:
            out.append(("", f"MPC slot {slot!r} ({SLOTS[slot].meaning}) is fed by no "
                            "parameter; bind one with `slot: " + slot + "`"))
        elif len(feeders) > 1:
            out.append((feeders[1], f"MPC slot {slot!r} is fed by several parameters "
                                    f"({', '.join(feeders)}); each slot takes exactly one"))
    return out
