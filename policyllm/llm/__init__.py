"""Language-model backends (llama.cpp, OpenAI-compatible HTTP, scripted) and typed outputs.

Every model output is generated under a grammar or JSON schema derived from a typed model and
parsed with ``json.loads`` + ``model_validate``; see ``generate_typed``.
"""

from .constraints import decision_constraint, grammar_names, load_grammar, proposal_constraint
from .errors import (
    BackendResponseError,
    BackendTimeout,
    BackendUnavailable,
    ConstraintNotApplied,
    ConstraintUnsupported,
    LLMError,
    OutputParseError,
)
from .factory import make_backend
from .lark_gbnf import grammar_to_lark, lark_parser, lark_to_gbnf
from .outputs import (
    DECISION_EXPLANATION_MAX_CHARS,
    DECISION_INSTRUCTION_MAX_CHARS,
    Decision,
    ProposalForm,
    decision_json_schema,
    parse_output,
    proposal_json_schema,
    proposal_model,
    proposal_values,
)
from .scripted import ScriptedBackend
from .structured import TypedResult, generate_typed, self_check
from .types import (
    Backend,
    ChatMessage,
    Constraint,
    GenerationResult,
    GrammarConstraint,
    JsonSchemaConstraint,
    Prompt,
)

__all__ = [
    "Backend",
    "BackendResponseError",
    "BackendTimeout",
    "BackendUnavailable",
    "ChatMessage",
    "Constraint",
    "ConstraintNotApplied",
    "ConstraintUnsupported",
    "DECISION_EXPLANATION_MAX_CHARS",
    "DECISION_INSTRUCTION_MAX_CHARS",
    "Decision",
    "GenerationResult",
    "GrammarConstraint",
    "JsonSchemaConstraint",
    "LLMError",
    "OutputParseError",
    "Prompt",
    "ProposalForm",
    "ScriptedBackend",
    "TypedResult",
    "decision_constraint",
    "decision_json_schema",
    "generate_typed",
    "grammar_names",
    "grammar_to_lark",
    "lark_parser",
    "lark_to_gbnf",
    "load_grammar",
    "make_backend",
    "parse_output",
    "proposal_constraint",
    "proposal_json_schema",
    "proposal_model",
    "proposal_values",
    "self_check",
]
