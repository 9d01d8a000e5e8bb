"""Coerce a raw proposal into finite numbers per known parameter; everything else is dropped.

Rules (each dropped key gets a plain reason):

- keys must be strings naming a parameter of the space (unknown names suggest a close match);
- ints and floats (Python, numpy, ``Decimal``, ``Fraction``) are accepted when finite;
- strings are accepted when ``float()`` reads them as a finite number (surrounding spaces are
  fine), or when they name one of the parameter's ``levels`` (``"high"``, case-insensitive);
- ``NaN``, ``±inf``, numbers too large for a float, booleans, ``None``, lists, dicts, arrays
  and any other type are dropped.
"""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

import numpy as np

from ..spec import ParameterSpace

__all__ = ["CoercedProposal", "coerce_proposal", "coerce_value", "describe_value"]

_MAX_REPR = 40


def describe_value(value: Any) -> str:
    """A short ``repr`` for reasons and logs (long values are cut)."""
    try:
        text = repr(value)
    except (RecursionError, TypeError, ValueError):
        text = f"<{type(value).__name__}>"
    return text if len(text) <= _MAX_REPR else text[: _MAX_REPR - 3] + "..."


@dataclass
class CoercedProposal:
    """Numbers per known parameter, plus what was dropped and how strings were read."""

    values: dict[str, float] = field(default_factory=dict)
    dropped: dict[str, str] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)  # name -> how a string was read


def _finite_or_reason(number: float) -> tuple[float | None, str | None]:
    if math.isnan(number):
        return None, "NaN is not a number the controller can use"
    if math.isinf(number):
        return None, "infinite values are not allowed"
    return number, None


def coerce_value(
    value: Any, levels: Mapping[str, float] | None = None
) -> tuple[float | None, str | None, str | None]:
    """Return ``(number, drop_reason, note)``: exactly one of number / drop_reason is set.

    ``note`` says how a string was read (a numeric string or a named level).
    """
    # bool is a subclass of int, and numpy's bool is not a number at all: check them first
    if isinstance(value, bool | np.bool_):
        return None, "booleans are not numbers", None
    if value is None:
        return None, "no value (null)", None
    if isinstance(value, numbers.Real | Decimal):
        try:
            number = float(value)
        except OverflowError:
            return None, "number is too large for a float", None
        number_or_none, reason = _finite_or_reason(number)
        return number_or_none, reason, None
    if isinstance(value, str):
        text = value.strip()
        if levels:
            by_name = {name.lower(): level for name, level in levels.items()}
            if text.lower() in by_name:
                return float(by_name[text.lower()]), None, f"level {text.lower()!r}"
        try:
            number = float(text)
        except ValueError:
            hint = ""
            if levels:
                hint = f" or one of the levels {', '.join(sorted(levels))}"
            return None, f"string {describe_value(value)} is not a number{hint}", None
        number_or_none, reason = _finite_or_reason(number)
        if reason is not None:
            return None, f"string {describe_value(value)}: {reason}", None
        return number_or_none, None, f"read from string {describe_value(value)}"
    if isinstance(value, Mapping | list | tuple | set | frozenset):
        return None, f"nested values ({type(value).__name__}) are not accepted", None
    if isinstance(value, complex):
        return None, "complex numbers are not accepted", None
    if hasattr(value, "shape"):  # numpy arrays (also 0-d), tensors
        return None, f"arrays ({type(value).__name__}) are not accepted", None
    return None, f"a {type(value).__name__} is not a number", None


def _key_label(key: Any) -> str:
    return key if isinstance(key, str) else describe_value(key)


def coerce_proposal(proposal: Mapping[Any, Any], space: ParameterSpace) -> CoercedProposal:
    """Coerce every entry of ``proposal``; never raises for odd keys or values."""
    out = CoercedProposal()
    names = space.parameters
    for key, value in proposal.items():
        label = _key_label(key)
        if not isinstance(key, str):
            out.dropped[label] = f"parameter names must be strings, got {type(key).__name__}"
            continue
        spec = names.get(key)
        if spec is None:
            close = difflib.get_close_matches(key, space.names, n=1, cutoff=0.75)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            out.dropped[label] = f"unknown parameter{hint}"
            continue
        number, reason, note = coerce_value(value, spec.levels)
        if number is None:
            out.dropped[label] = reason or "not a number"
            continue
        out.values[key] = number
        if note is not None:
            out.notes[key] = note
    return out
