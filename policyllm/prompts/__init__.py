"""Prompt templates (jinja2, inside the package) and the functions that render them."""

from .render import (
    CHANNEL_UNITS,
    Example,
    render_channels,
    render_current,
    render_decision_prompt,
    render_parameter_table,
    render_template,
    render_tuner_prompt,
)

__all__ = [
    "CHANNEL_UNITS",
    "Example",
    "render_channels",
    "render_current",
    "render_decision_prompt",
    "render_parameter_table",
    "render_template",
    "render_tuner_prompt",
]
