"""Render the decision and tuner prompts (jinja2 templates shipped inside the package).

Each template has a ``system`` and a ``user`` block; rendering returns chat messages, which
the backend turns into the model's own chat format. The state window is a plain mapping of
channel name → samples (oldest first); the decision prompt shows it compactly
(``window.py``), the tuner prompt as samples (:func:`render_channels`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

import jinja2

from ..llm.types import ChatMessage
from ..spec import ParameterSpace, ParameterSpec
from .window import WINDOW_LEGEND, window_lines

__all__ = [
    "CHANNEL_UNITS",
    "Example",
    "render_decision_prompt",
    "render_tuner_prompt",
    "render_template",
    "render_channels",
    "render_parameter_table",
    "render_current",
]

CHANNEL_UNITS: dict[str, str] = {
    "s_pos": "m",
    "d_pos": "m",
    "s_speed": "m/s",
    "d_speed": "m/s",
    "d_left": "m",
    "d_right": "m",
    "time": "s",
}
"""Units of the LLMxRobot robot-state channels."""


@dataclass(frozen=True)
class Example:
    """A worked tuner example: request → answer (compact JSON)."""

    request: str
    answer: str


@lru_cache(maxsize=1)
def _environment() -> jinja2.Environment:
    folder = resources.files("policyllm.prompts") / "templates"
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(folder)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=False,
        autoescape=False,  # plain-text prompts, never HTML  # noqa: S701
    )


def render_template(name: str, **context: Any) -> list[ChatMessage]:
    """Render ``templates/<name>.j2`` into a system and a user message."""
    template = _environment().get_template(f"{name}.j2")
    ctx = template.new_context(context)
    out: list[ChatMessage] = []
    for role in ("system", "user"):
        block = template.blocks.get(role)
        if block is None:
            raise ValueError(f"template {name}.j2 has no {role!r} block")
        text = "".join(block(ctx)).strip()
        if text:
            out.append(ChatMessage(role, text))  # type: ignore[arg-type]
    return out


def _number(value: float, decimals: int) -> str:
    if not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    text = f"{value:.{decimals}f}"
    return "0" if text.strip("-0.") == "" else text


def render_channels(
    window: Mapping[str, Sequence[float]],
    units: Mapping[str, str] | None = None,
    decimals: int = 2,
    max_samples: int | None = None,
) -> list[str]:
    """``name [unit]: v1 v2 ...`` per channel; ``max_samples`` keeps evenly spaced samples."""
    units = {**CHANNEL_UNITS, **(units or {})}
    lines = []
    for name, samples in window.items():
        values = [float(v) for v in samples]
        if max_samples is not None and len(values) > max_samples >= 2:
            step = (len(values) - 1) / (max_samples - 1)
            values = [values[round(i * step)] for i in range(max_samples)]
        unit = units.get(name)
        label = f"{name} [{unit}]" if unit else name
        lines.append(f"{label}: " + " ".join(_number(v, decimals) for v in values))
    return lines


def _as_text(item: Any) -> str:
    """A hint or memory line from a string, a Memory, or a retrieval hit."""
    if isinstance(item, str):
        return item
    inner = getattr(item, "item", item)
    render = getattr(inner, "render", None)
    if callable(render):
        return str(render())
    text = getattr(inner, "text", None)
    if isinstance(text, str):
        return text
    raise TypeError(f"cannot turn {item!r} into prompt text")


def render_decision_prompt(
    instruction: str,
    window: Mapping[str, Sequence[float]],
    flags: Mapping[str, bool] | None = None,
    hints: Sequence[Any] = (),
    decimals: int = 2,
) -> list[ChatMessage]:
    """Decision prompt: the fixed system text (with the window legend), then the retrieved
    hints, the instruction and the question, and last the compact window
    (:func:`policyllm.prompts.window.window_lines`).

    Everything before the window depends on the instruction only, so llama.cpp reuses its
    evaluated prefix from window to window. ``window``: channel -> samples oldest first
    (LLMxRobot names); ``flags``: e.g. reversing, crashed, facing_wall; ``hints``: strings or
    retrieved memories.
    """
    return render_template(
        "decision",
        legend=WINDOW_LEGEND,
        instruction=instruction.strip(),
        lines=window_lines(window, flags, decimals),
        hints=[_as_text(h) for h in hints],
    )


def _value(value: float) -> str:
    return f"{value:g}"


def _parameter_row(name: str, spec: ParameterSpec, form: str, descriptions: bool) -> str:
    row = f"{name} [{spec.unit}] {_value(spec.min)}..{_value(spec.max)}, " \
          f"default {_value(spec.default)}"
    if form == "levels" and spec.levels:
        row += ", " + "/".join(spec.levels)
    if descriptions and spec.description:
        row += f": {spec.description}"
    return row


def render_parameter_table(
    space: ParameterSpace, form: str = "levels", descriptions: bool = True
) -> list[str]:
    """One line per parameter: name, unit, range, default, levels, meaning. It does not change
    between calls, so llama.cpp reuses its evaluated prompt prefix."""
    return [_parameter_row(name, spec, form, descriptions)
            for name, spec in space.parameters.items()]


def render_current(space: ParameterSpace, current: Mapping[str, float] | None) -> str:
    """The current values that differ from the defaults (``all defaults`` when none do)."""
    if not current:
        return "all defaults"
    changed = [
        f"{name} {_value(float(current[name]))}"
        for name, spec in space.parameters.items()
        if name in current and not math.isclose(float(current[name]), spec.default,
                                                rel_tol=1e-9, abs_tol=1e-9)
    ]
    return ", ".join(changed) + ", others default" if changed else "all defaults"


def render_tuner_prompt(
    instruction: str,
    space: ParameterSpace,
    current: Mapping[str, float] | None = None,
    memories: Sequence[Any] = (),
    form: str = "levels",
    window: Mapping[str, Sequence[float]] | None = None,
    units: Mapping[str, str] | None = None,
    examples: Sequence[Example] = (),
    descriptions: bool = True,
    decimals: int = 2,
) -> list[ChatMessage]:
    """Tuner prompt: the parameter table from the space (first: it never changes, so its
    evaluation is reused), current values, retrieved memories, optionally the state window and
    worked examples, then the request."""
    if form not in ("numeric", "levels"):
        raise ValueError(f"unknown proposal form {form!r}")
    return render_template(
        "tuner",
        instruction=instruction.strip(),
        form=form,
        parameters=render_parameter_table(space, form, descriptions),
        current=render_current(space, current),
        memories=[_as_text(m) for m in memories],
        channels=render_channels(window, units, decimals) if window else [],
        examples=list(examples),
    )
