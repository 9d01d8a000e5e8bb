"""Typed behaviour specs: conditions over state-window features, combined with all/any/not.

(The data model; evaluation over a StateWindow is added by the decision-stage work.)
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["Condition", "AllOf", "AnyOf", "NotOf", "Expr", "BehaviourSpec"]

Comparison = Literal["<", "<=", ">", ">=", "==", "!="]
Over = Literal["mean", "every", "any", "last", "min", "max"]


class Condition(BaseModel):
    """``<over>(<feature>) <op> <threshold>``, e.g. mean |s_speed| < 0.1 m/s."""

    model_config = ConfigDict(extra="forbid")

    feature: str = Field(description="a channel name such as s_speed, or abs_d_pos")
    op: Comparison
    threshold: float
    over: Over = "mean"


class AllOf(BaseModel):
    model_config = ConfigDict(extra="forbid")
    all: list[Expr]


class AnyOf(BaseModel):
    model_config = ConfigDict(extra="forbid")
    any: list[Expr]


class NotOf(BaseModel):
    model_config = ConfigDict(extra="forbid")
    not_: Expr = Field(alias="not")


Expr = Condition | AllOf | AnyOf | NotOf


class BehaviourSpec(BaseModel):
    """A named behaviour the decision stage can check deterministically."""

    model_config = ConfigDict(extra="forbid")

    description: str
    when: Expr
    correction: str = Field(
        default="", description="instruction sent to the tuner when the behaviour fails"
    )
    parameters: list[str] = Field(
        default_factory=list,
        description="names of numbers copied from the instruction (e.g. speed for 'faster than X')",
    )


AllOf.model_rebuild()
AnyOf.model_rebuild()
NotOf.model_rebuild()
