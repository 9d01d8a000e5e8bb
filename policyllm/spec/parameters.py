"""The parameter space: every tunable the model may propose, with unit, range and default."""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from .errors import Problem
from .relations import LinearRelation, RelationSyntaxError, parse_relation
from .slots import SLOT_NAMES, SlotName, binding_problems

__all__ = ["ParameterSpec", "ParameterSpace", "semantic_problems", "mpc_binding_problems"]


class ParameterSpec(BaseModel):
    """One tunable: unit, inclusive range [min, max], default, optional per-update step limit."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    unit: str = Field(description="physical unit, '-' for a dimensionless weight")
    min: float
    max: float
    default: float
    description: str = ""
    max_step: float | None = Field(
        default=None, description="largest change allowed in one update (same unit)"
    )
    levels: dict[str, float] | None = Field(
        default=None,
        description="named settings (e.g. low/normal/high) that a typed proposal may use",
    )
    slot: SlotName | None = Field(
        default=None,
        description="the MPC slot (cost weight or bound) this parameter feeds; see "
        "policyllm.spec.slots.SLOTS",
    )

    @field_validator("min", "max", "default", "max_step")
    @classmethod
    def _finite(cls, value: float | None) -> float | None:
        if value is not None and not math.isfinite(value):
            raise ValueError("must be a finite number")
        return value

    @property
    def span(self) -> float:
        """Range width used to scale distances (1.0 for a degenerate range)."""
        width = self.max - self.min
        return width if width > 0 else 1.0


class ParameterSpace(BaseModel):
    """Named parameters plus linear relations between them (``v_min + 0.5 <= v_max``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    parameters: dict[str, ParameterSpec]
    relations: list[str] = Field(default_factory=list)

    @cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(self.parameters)

    @cached_property
    def linear_relations(self) -> tuple[LinearRelation, ...]:
        out: list[LinearRelation] = []
        for text in self.relations:
            out.extend(parse_relation(text))
        return tuple(out)

    @cached_property
    def bindings(self) -> dict[str, str]:
        """MPC slot -> the parameter that feeds it (first one, for spaces that bind a slot twice)."""
        out: dict[str, str] = {}
        for name, spec in self.parameters.items():
            if spec.slot is not None and spec.slot not in out:
                out[spec.slot] = name
        return out

    def slot(self, slot: str) -> str:
        """The name of the parameter bound to MPC slot ``slot`` (KeyError when none is)."""
        if slot not in SLOT_NAMES:
            raise KeyError(f"{slot!r} is not an MPC slot; known: {', '.join(SLOT_NAMES)}")
        try:
            return self.bindings[slot]
        except KeyError:
            raise KeyError(f"no parameter of the space feeds the MPC slot {slot!r}") from None

    def has_slot(self, slot: str) -> bool:
        return slot in self.bindings

    def by_slot(self, values: dict[str, float]) -> dict[str, float]:
        """``values`` (keyed by parameter name) re-keyed by the slots they feed."""
        return {slot: values[name] for slot, name in self.bindings.items() if name in values}

    def defaults(self) -> dict[str, float]:
        return {name: spec.default for name, spec in self.parameters.items()}

    def lower(self) -> np.ndarray:
        return np.array([s.min for s in self.parameters.values()], dtype=float)

    def upper(self) -> np.ndarray:
        return np.array([s.max for s in self.parameters.values()], dtype=float)

    def relation_matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) with A @ x <= b for every relation, x ordered as ``names``."""
        index = {n: i for i, n in enumerate(self.names)}
        rels = self.linear_relations
        a = np.zeros((len(rels), len(self.names)))
        b = np.zeros(len(rels))
        for row, rel in enumerate(rels):
            for name, c in rel.coeffs.items():
                a[row, index[name]] = c
            b[row] = rel.bound
        return a, b

    def to_vector(self, values: dict[str, float]) -> np.ndarray:
        return np.array([float(values[n]) for n in self.names], dtype=float)

    def to_dict(self, vector: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, vector, strict=True)}

    def violations(self, values: dict[str, float], tol: float = 1e-7) -> list[str]:
        """Plain sentences for every range or relation that ``values`` breaks (empty: valid)."""
        out: list[str] = []
        for name, spec in self.parameters.items():
            if name not in values:
                out.append(f"{name} is missing")
                continue
            v = values[name]
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                out.append(f"{name}={v!r} is not a finite number")
            elif v < spec.min - tol or v > spec.max + tol:
                out.append(f"{name}={v:g} is outside [{spec.min:g}, {spec.max:g}] {spec.unit}")
        if out:
            return out
        for rel in self.linear_relations:
            if not rel.holds(values, tol):
                out.append(f"relation {rel.text!r} is violated")
        return out

    def contains(self, values: dict[str, float], tol: float = 1e-7) -> bool:
        return not self.violations(values, tol)


def _point_exists(space: ParameterSpace) -> bool:
    """True when some point satisfies every range and relation (a small LP)."""
    from scipy.optimize import linprog

    a, b = space.relation_matrix()
    n = len(space.names)
    res = linprog(
        np.zeros(n),
        A_ub=a if len(b) else None,
        b_ub=b if len(b) else None,
        bounds=list(zip(space.lower(), space.upper(), strict=True)),
        method="highs",
    )
    return res.status == 0


def mpc_binding_problems(space: ParameterSpace, prefix: str = "") -> list[Problem]:
    """Problems of a space that drives the MPC: a parameter no slot consumes, a slot no
    parameter (or several) feeds."""
    loc = (prefix + ".") if prefix else ""
    feeders: dict[str, list[str]] = {}
    unbound: list[str] = []
    for name, spec in space.parameters.items():
        if spec.slot is None:
            unbound.append(name)
        else:
            feeders.setdefault(spec.slot, []).append(name)
    out: list[Problem] = []
    for name, message in binding_problems(feeders, unbound):
        where = f"{loc}parameters.{name}.slot" if name else f"{loc}parameters"
        if name in unbound:
            where = f"{loc}parameters.{name}"
        out.append(Problem(where, message))
    return out


def semantic_problems(space: ParameterSpace, prefix: str = "") -> list[Problem]:
    """Problems pydantic cannot see: ranges, defaults, relations and their consistency."""
    loc = (prefix + ".") if prefix else ""
    problems: list[Problem] = []
    if not space.parameters:
        problems.append(Problem(f"{loc}parameters", "declares no parameter"))
    ranges_ok = True
    for name, spec in space.parameters.items():
        where = f"{loc}parameters.{name}"
        if spec.min >= spec.max:
            ranges_ok = False
            problems.append(
                Problem(f"{where}.min", f"min ({spec.min:g}) must be below max ({spec.max:g})")
            )
        elif not spec.min <= spec.default <= spec.max:
            problems.append(
                Problem(
                    f"{where}.default",
                    f"default {spec.default:g} is outside the range [{spec.min:g}, {spec.max:g}]",
                )
            )
        if spec.max_step is not None and spec.max_step <= 0:
            problems.append(Problem(f"{where}.max_step", "max_step must be positive"))
        for level, value in (spec.levels or {}).items():
            if not spec.min <= value <= spec.max:
                problems.append(
                    Problem(
                        f"{where}.levels.{level}",
                        f"level {level!r} = {value:g} is outside [{spec.min:g}, {spec.max:g}]",
                    )
                )
    relations_ok = True
    for index, text in enumerate(space.relations):
        where = f"{loc}relations.{index}"
        try:
            rels = parse_relation(text)
        except RelationSyntaxError as exc:
            relations_ok = False
            problems.append(Problem(where, str(exc)))
            continue
        unknown = sorted({n for r in rels for n in r.coeffs} - set(space.parameters))
        if unknown:
            relations_ok = False
            problems.append(
                Problem(where, f"{text!r} names unknown parameter(s): {', '.join(unknown)}")
            )
            continue
        defaults = space.defaults()
        if not all(r.holds(defaults) for r in rels):
            problems.append(Problem(where, f"the defaults violate {text!r}"))
    if ranges_ok and relations_ok and space.parameters and not _point_exists(space):
        problems.append(
            Problem(
                f"{loc}relations",
                "no parameter set satisfies every range and relation together",
            )
        )
    return problems
