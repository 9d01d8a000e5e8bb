"""Varied, reproducible decision and tuner prompts for benchmarks and parse-rate tests.

The state windows are synthetic (random but plausible channels of a 1:10 car), so this module
needs neither the simulator nor ``policyllm.state``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..llm.types import ChatMessage
from ..spec import ParameterSpace
from .render import render_decision_prompt, render_tuner_prompt

__all__ = ["SamplePrompt", "decision_prompts", "tuner_prompts", "DECISION_INSTRUCTIONS",
           "TUNER_REQUESTS", "BENCH_HINTS"]

DECISION_INSTRUCTIONS = (
    "Don't move",
    "Reverse the car",
    "Drive forward",
    "Oscillate from side to side",
    "Drive close to the left wall",
    "Stay on the centerline",
    "Drive faster than 3 m/s",
    "Follow the racing line",
    "Keep away from the right wall",
    "Drive slower than 1.5 m/s",
    "Drive normally",
    "Stop weaving",
)

TUNER_REQUESTS = (
    "Stay away from the walls",
    "Drive on the centerline",
    "Drive at 1.25 m/s",
    "Reverse the car at -1 m/s",
    "Drive smoothly",
    "Drive faster",
    "Stop the car",
    "Follow the racing line closely",
    "Stop oscillating",
    "Brake more gently",
    "Take corners faster",
    "Drive slower, at most 2 m/s",
    "Keep a larger distance to the boundaries",
    "Drive normally again",
)


@dataclass(frozen=True)
class SamplePrompt:
    kind: str  # "decision" | "tuner"
    instruction: str
    messages: list[ChatMessage]


BENCH_HINTS = (
    "d_pos is the offset from the racing line; the car is on it while |d_pos| stays within "
    "0.3 m.",
    "On the centerline the two wall distances are about equal, |d_left - d_right| below 0.3 m.",
    "The car drives forward when s_speed stays above 0.1 m/s and s_pos grows.",
)
"""Three hints of the length retrieval returns (``top_k`` 3), for judge prompts of run-time
size."""


def _window(rng: np.random.Generator, samples: int) -> tuple[dict[str, list[float]],
                                                             dict[str, bool]]:
    speed = rng.choice([0.0, -1.0, 1.2, 2.5, 4.0]) + rng.normal(0, 0.15)
    offset = rng.normal(0, 0.4)
    weave = rng.choice([0.0, 0.0, 0.5])
    width = rng.uniform(1.4, 2.6)  # [m] track width
    t = np.arange(samples)
    dt = 0.2  # [s] between samples
    d_pos = offset + weave * np.sin(t * 1.3) + rng.normal(0, 0.03, samples)
    s_speed = speed + rng.normal(0, 0.05, samples)
    s_pos = rng.uniform(0, 80) + np.cumsum(s_speed) * dt
    d_left = np.clip(width / 2 - d_pos, 0.05, None)
    d_right = np.clip(width / 2 + d_pos, 0.05, None)
    window = {
        "s_pos": s_pos.round(2).tolist(),
        "d_pos": d_pos.round(2).tolist(),
        "s_speed": s_speed.round(2).tolist(),
        "d_speed": (np.gradient(d_pos) / dt).round(2).tolist(),
        "d_left": d_left.round(2).tolist(),
        "d_right": d_right.round(2).tolist(),
    }
    flags = {"reversing": bool(speed < -0.1), "crashed": bool(rng.random() < 0.08),
             "facing_wall": False}
    return window, flags


def decision_prompts(count: int, seed: int = 0, samples: int = 6,
                     hints: tuple[str, ...] = (),
                     instructions: Sequence[str] = DECISION_INSTRUCTIONS) -> list[SamplePrompt]:
    """``count`` decision prompts cycling through ``instructions``, each with a new window
    (all six LLMxRobot channels and the three flags, as the decision stage renders them)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        instruction = instructions[i % len(instructions)]
        window, flags = _window(rng, samples)
        out.append(SamplePrompt("decision", instruction,
                                render_decision_prompt(instruction, window, flags, hints)))
    return out


def tuner_prompts(space: ParameterSpace, count: int, seed: int = 0, form: str = "levels",
                  memories: tuple[str, ...] = ()) -> list[SamplePrompt]:
    """``count`` tuner prompts cycling through the requests, from varied current values."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        request = TUNER_REQUESTS[i % len(TUNER_REQUESTS)]
        current = space.defaults()
        for name, spec in space.parameters.items():
            if rng.random() < 0.3:
                current[name] = round(float(rng.uniform(spec.min, spec.max)), 2)
        _restore_relations(space, current)
        out.append(SamplePrompt("tuner", request,
                                render_tuner_prompt(request, space, current, memories, form,
                                                    descriptions=False)))
    return out


def _restore_relations(space: ParameterSpace, values: dict[str, float]) -> None:
    """Put the parameters of every relation ``values`` breaks back to their defaults (the
    defaults satisfy every relation, so this ends with a valid set)."""
    defaults = space.defaults()
    broken = [rel for rel in space.linear_relations if not rel.holds(values)]
    while broken:
        for rel in broken:
            values.update({name: defaults[name] for name in rel.coeffs})
        broken = [rel for rel in space.linear_relations if not rel.holds(values)]
