"""The output constraints of the stages, built from the typed models and the grammar files."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from ..resources import resource_dir
from ..spec import ParameterSpace
from .errors import ConstraintUnsupported
from .gbnf import Grammar
from .lark_gbnf import lark_to_grammar
from .outputs import DEFAULT_MAX_KEYS, ProposalForm, decision_json_schema, proposal_json_schema
from .schema_grammar import schema_to_grammar
from .types import Constraint, GrammarConstraint, JsonSchemaConstraint

__all__ = ["load_grammar", "decision_constraint", "proposal_constraint", "grammar_names",
           "longest_output_chars", "constraint_grammar"]


@lru_cache(maxsize=16)
def load_grammar(name: str) -> GrammarConstraint:
    """``grammars/<name>.lark`` as a constraint."""
    path = resource_dir("grammars") / f"{name}.lark"
    if not path.is_file():
        known = ", ".join(grammar_names()) or "none"
        raise FileNotFoundError(f"no grammar {name!r} in {path.parent} (known: {known})")
    return GrammarConstraint(path.read_text(encoding="utf-8"), name=name)


INPUT_GRAMMARS = frozenset({"instruction"})  # parse what people write; never constrain the model


def grammar_names() -> list[str]:
    """The shipped output grammars (the ones a model can be held to)."""
    return sorted(p.stem for p in resource_dir("grammars").glob("*.lark")
                  if p.stem not in INPUT_GRAMMARS)


def decision_constraint(backend: Any = None, explain: bool = False) -> Constraint:
    """The decision's constraint: the lark grammar (action always agrees with adhering) where
    the backend applies grammars, else the Decision JSON schema."""
    if backend is None or getattr(backend, "supports_grammar", False):
        return load_grammar("decision_explained" if explain else "decision")
    return JsonSchemaConstraint(decision_json_schema(), name="Decision")


def proposal_constraint(space: ParameterSpace, form: ProposalForm = "levels",
                        max_keys: int = DEFAULT_MAX_KEYS) -> Constraint:
    """JSON schema of a proposal over ``space`` (numeric or levels form)."""
    schema = proposal_json_schema(space, form, max_keys)
    return JsonSchemaConstraint(schema, name=str(schema["title"]))


def longest_output_chars(constraint: Constraint) -> int | None:
    """Characters of the longest output the constraint allows (None: unbounded). It bounds
    the tokens too: with ``max_tokens`` at least this, a constrained answer is never cut."""
    return constraint_grammar(constraint).longest()


def constraint_grammar(constraint: Constraint) -> Grammar:
    """The grammar tree of a constraint (``schema_grammar`` for a JSON schema, lark's loader
    and ``lark_gbnf`` for a lark grammar); ``.to_gbnf()`` gives llama.cpp's text."""
    if isinstance(constraint, JsonSchemaConstraint):
        return schema_to_grammar(constraint.schema)
    if isinstance(constraint, GrammarConstraint):
        return lark_to_grammar(constraint.lark)
    raise ConstraintUnsupported(f"unknown constraint type {type(constraint).__name__}")
