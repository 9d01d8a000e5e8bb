"""Typed model outputs: the decision, and the tuner's proposal generated from a parameter space.

Every output is parsed the same way: ``json.loads`` and pydantic ``model_validate``; nothing
else. The JSON schemas here bound every string and number, so a grammar compiled from them
finishes well before ``max_tokens``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from functools import lru_cache
from typing import Annotated, Any, ClassVar, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator

from ..spec import ParameterSpace
from .errors import OutputParseError

__all__ = [
    "Decision",
    "DECISION_INSTRUCTION_MAX_CHARS",
    "DECISION_EXPLANATION_MAX_CHARS",
    "ProposalForm",
    "DEFAULT_MAX_KEYS",
    "proposal_model",
    "proposal_json_schema",
    "decision_json_schema",
    "proposal_values",
    "parse_output",
]

DECISION_INSTRUCTION_MAX_CHARS = 64
DECISION_EXPLANATION_MAX_CHARS = 48

ProposalForm = Literal["numeric", "levels"]
M = TypeVar("M", bound=BaseModel)


class Decision(BaseModel):
    """The decision stage's answer: does the car do what was asked, and what to change if not."""

    model_config = ConfigDict(extra="forbid")

    adhering: bool = Field(description="true when the car does what the instruction asks")
    action: Literal["continue", "change"] = Field(
        description="continue: keep the parameters; change: ask the tuner for new ones"
    )
    instruction: str = Field(
        max_length=DECISION_INSTRUCTION_MAX_CHARS,
        description="what the tuner should make the car do; empty when continuing",
    )
    explanation: str | None = Field(
        default=None, max_length=DECISION_EXPLANATION_MAX_CHARS, description="short reason"
    )

    @model_validator(mode="after")
    def _action_agrees(self) -> Decision:
        if self.adhering != (self.action == "continue"):
            raise ValueError("action must be 'continue' when adhering and 'change' otherwise")
        return self


def decision_json_schema() -> dict[str, Any]:
    """JSON schema of the decision (keys in the order the model writes them)."""
    return Decision.model_json_schema()


def _space_key(space: ParameterSpace) -> str:
    return json.dumps(space.model_dump(mode="json"))  # keeps the declared order


DEFAULT_MAX_KEYS = 4
"""Parameters one proposal may set: keeps answers short and bounds the grammar."""


class _ProposalBase(BaseModel):
    model_config = ConfigDict(extra="forbid")
    max_keys: ClassVar[int] = DEFAULT_MAX_KEYS

    @model_validator(mode="after")
    def _key_count(self) -> _ProposalBase:
        count = len(self.model_dump(exclude_none=True))
        if count == 0:
            raise ValueError("a proposal must set at least one parameter")
        if count > self.max_keys:
            raise ValueError(f"a proposal may set at most {self.max_keys} parameters, got {count}")
        return self

    @classmethod
    def __get_pydantic_json_schema__(cls, core_schema: Any, handler: Any) -> dict[str, Any]:
        """The model's schema plus the key count its validator enforces."""
        schema = handler.resolve_ref_schema(handler(core_schema))
        schema["minProperties"] = 1
        schema["maxProperties"] = cls.max_keys
        return schema


def _unset_is_absent(schema: dict[str, Any]) -> None:
    """An unset key is left out, never written as null: the schema shows no default."""
    schema.pop("default", None)


@lru_cache(maxsize=32)
def _proposal_model(space_json: str, form: ProposalForm, max_keys: int) -> type[BaseModel]:
    space = ParameterSpace.model_validate_json(space_json)
    fields: dict[str, Any] = {}
    for name, spec in space.parameters.items():
        number = Annotated[float, Field(ge=spec.min, le=spec.max)]
        annotation: Any = number
        if form == "levels" and spec.levels:
            annotation = Literal[tuple(spec.levels)] | number  # type: ignore[valid-type]
        # not Optional: null is refused (by the schema and the model alike); None = not set
        fields[name] = (annotation, Field(None, description=_describe(spec),
                                          json_schema_extra=_unset_is_absent))
    title = "NumericProposal" if form == "numeric" else "LevelsProposal"
    model = create_model(title, __base__=_ProposalBase, **fields)
    model.max_keys = max_keys
    return model


def proposal_model(space: ParameterSpace, form: ProposalForm = "numeric",
                   max_keys: int = DEFAULT_MAX_KEYS) -> type[BaseModel]:
    """Pydantic model of a tuner proposal over ``space``.

    Keys are the space's parameter names, all optional, 1..``max_keys`` set; values are numbers
    inside ``[min, max]`` (``numeric``), or also one of the parameter's level names (``levels``).
    """
    if form not in ("numeric", "levels"):
        raise ValueError(f"unknown proposal form {form!r}")
    if max_keys < 1:
        raise ValueError("max_keys must be at least 1")
    return _proposal_model(_space_key(space), form, min(max_keys, len(space.parameters)))


def _describe(spec: Any) -> str:
    text = f"[{spec.unit}] {spec.description}".strip()
    return text


def proposal_json_schema(space: ParameterSpace, form: ProposalForm = "numeric",
                         max_keys: int = DEFAULT_MAX_KEYS) -> dict[str, Any]:
    """JSON schema of a proposal over ``space``: ``proposal_model(...).model_json_schema()``
    (no nulls, bounded numbers, 1..max_keys keys)."""
    return proposal_model(space, form, max_keys).model_json_schema()


def proposal_values(proposal: BaseModel | Mapping[str, Any], space: ParameterSpace) -> dict[str, float]:
    """Numbers of a proposal: level names become the space's level values; unset keys drop out."""
    raw = proposal.model_dump(exclude_none=True) if isinstance(proposal, BaseModel) else proposal
    out: dict[str, float] = {}
    for name, value in raw.items():
        if value is None:
            continue
        spec = space.parameters.get(name)
        if spec is None:
            raise KeyError(f"{name!r} is not a parameter of the space")
        if isinstance(value, str):
            if not spec.levels or value not in spec.levels:
                raise ValueError(f"{name}: {value!r} is not one of its levels")
            out[name] = float(spec.levels[value])
        else:
            out[name] = float(value)
    return out


def parse_output(text: str, model: type[M], finish_reason: str = "") -> M:
    """Parse a model output: ``json.loads`` then strict ``model_validate`` (no salvage, no
    coercion of "yes" to true)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        cut = " (cut off by max_tokens)" if finish_reason == "length" else ""
        raise OutputParseError(f"output is not JSON{cut}: {exc}", text, finish_reason) from None
    try:
        return model.model_validate(data, strict=True)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in exc.errors()
        )
        raise OutputParseError(
            f"output does not fit {model.__name__}: {problems}", text, finish_reason
        ) from None
