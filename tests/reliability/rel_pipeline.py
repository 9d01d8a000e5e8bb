"""Helpers for the closed-loop fault tests: a profile that needs no model files and scripted
replies that answer a decision with "change" and a proposal with a given set."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from policyllm.llm import ScriptedBackend
from policyllm.llm.types import GrammarConstraint, JsonSchemaConstraint
from policyllm.spec import Profile, default_profile

FIRST_COMMIT = {"v_max": 2.5}  # the first cycle's proposal: the last-known-good set after it


def llm_profile(rag: bool = False, top_k: int = 0, **decision: Any) -> Profile:
    """The default profile with model decisions every 2 s and no retrieval (no embedder)."""
    base = default_profile()
    return base.model_copy(update={
        "decision": base.decision.model_copy(update={"mode": "llm", "rag": rag, **decision}),
        "tuner": base.tuner.model_copy(update={"top_k": top_k}),
    })


def is_decision(constraint: Any) -> bool:
    if isinstance(constraint, GrammarConstraint):
        return "adhering" in constraint.lark
    if isinstance(constraint, JsonSchemaConstraint):
        return "adhering" in constraint.schema.get("properties", {})
    return False


def change_and_propose(proposal: Mapping[str, Any] = FIRST_COMMIT) -> ScriptedBackend:
    """Every decision: change; every proposal: ``proposal``."""

    def reply(prompt: Any, constraint: Any) -> str:
        if is_decision(constraint):
            return json.dumps({"adhering": False, "action": "change",
                               "instruction": "slow down"})
        return json.dumps(dict(proposal))

    return ScriptedBackend([reply], cycle=True)


def requests(seconds: float, period_s: float = 2.0, first_s: float = 2.0) -> list[str]:
    """A new instruction every period (each cycle is a fresh request, never a cached one)."""
    out = []
    k = 0
    while first_s + k * period_s < seconds:
        out.append(f"t={first_s + k * period_s:g}:Drive at 2.5 m/s (request {k})")
        k += 1
    return out
