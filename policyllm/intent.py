"""What a behaviour's instruction says, in slots: the declared intent of a behaviour.

A behaviour in ``behaviours.yaml`` may declare an ``intent``: the slots an instruction must
name for the behaviour to be meant (parsed by :mod:`policyllm.stages.instruction`), and the
direction, side and motion the behaviour implies. An instruction naming a contradicting
direction or side is never bound to it.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["Direction", "Side", "Motion", "ComparisonSlot", "BehaviourIntent", "CONCEPTS"]

Direction = Literal["forward", "backward"]
Side = Literal["left", "right", "both"]
Motion = Literal["stop", "move"]
ComparisonSlot = Literal["above", "below", "at_least", "at_most", "between", "exactly"]
CONCEPTS = ("wall", "near", "away", "center", "racing_line", "oscillate", "fast", "slow",
            "normal", "recover", "speed", "stop", "move", "backward", "forward")


class BehaviourIntent(BaseModel):
    """The slots that select a behaviour, and what it implies."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    concepts: list[Literal[CONCEPTS]] = Field(  # type: ignore[valid-type]
        default_factory=list, description="slot words the instruction must all say")
    any_concepts: list[Literal[CONCEPTS]] = Field(  # type: ignore[valid-type]
        default_factory=list, description="slot words of which the instruction says one")
    direction: Direction | None = Field(None, description="the direction the behaviour drives")
    side: Side | None = Field(None, description="the side of the track it keeps to")
    motion: Motion | None = Field(None, description="whether the car stands or moves")
    needs: list[Literal["direction", "side", "motion"]] = Field(
        default_factory=list, description="implied slots the instruction must state (equal)")
    comparisons: list[ComparisonSlot | Literal["none"]] = Field(
        default_factory=list, description="comparisons the instruction may state; empty: any")
    speeds: int = Field(0, ge=0, le=2, description="speeds [m/s] the instruction must give")
    distances: int = Field(0, ge=0, le=2, description="distances [m] it must give")
    priority: int = Field(1, ge=0, le=9, description="breaks ties between equal matches")

    def requirements(self) -> int:
        """How many things an instruction must say to select this behaviour."""
        return (len(self.concepts) + int(bool(self.any_concepts)) + len(self.needs)
                + int(bool(self.comparisons)) + self.speeds + self.distances)
