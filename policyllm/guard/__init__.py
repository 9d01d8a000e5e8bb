"""The guard: coerce, merge, rate-limit, project (cvxpy DPP) and check feasibility before a
commit; the store that swaps committed parameter sets atomically."""

from .coerce import CoercedProposal, coerce_proposal, coerce_value
from .feasibility import (
    FeasibilityContext,
    FeasibilityResult,
    check_feasibility,
    reachable_intervals,
    repair_constraints,
)
from .guard import DEFAULT_TOLERANCE, Guard
from .projection import DEFAULT_SOLVER, SOLVERS, Projector
from .store import CommitRecord, ParameterStore
from .verdict import STATUSES, ParameterChange, Status, StepTiming, Verdict

__all__ = [
    "Guard",
    "Verdict",
    "ParameterChange",
    "StepTiming",
    "Status",
    "STATUSES",
    "ParameterStore",
    "CommitRecord",
    "FeasibilityContext",
    "FeasibilityResult",
    "check_feasibility",
    "reachable_intervals",
    "repair_constraints",
    "CoercedProposal",
    "coerce_proposal",
    "coerce_value",
    "Projector",
    "SOLVERS",
    "DEFAULT_SOLVER",
    "DEFAULT_TOLERANCE",
]
