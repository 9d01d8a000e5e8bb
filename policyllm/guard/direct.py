"""Re-solve a compiled DPP cvxpy problem by calling its solver directly.

cvxpy canonicalises a DPP problem once into an affine map from the parameter vector to the
solver's data (its ``ParamConeProg``). Each ``problem.solve()`` then re-applies that map by
building several scipy sparse matrices, re-validating every parameter value and unpacking the
answer through its reduction chain. For the guard's small problems that path costs 3-10 times
the solver itself (``bench guard``: 1.7 s of cvxpy data path against 0.6 s of Clarabel and HiGHS
in 1,200 reviews). :class:`DirectProgram` keeps cvxpy's canonicalisation and its solver
interfaces (cones, settings, status maps) and replaces only the per-solve data path:

- the parameter values are written into cvxpy's parameter vector (column layout from cvxpy);
- the constraint data ``[A b]``, the objective ``[q d]``, ``P`` and variable bounds are one
  sparse product each with cvxpy's condensed tensors, into a sparsity pattern fixed at compile
  time (so Clarabel's data ``update`` can reuse its factorisation structure);
- the solver is called (Clarabel; HiGHS for LPs; DAQP, a dual active-set QP solver, on
  Clarabel's conic data) and the variables are read back from the primal vector at cvxpy's own
  column offsets.

Only problems whose cones are equalities and non-negative orthants are taken (LPs and QPs);
anything else raises :class:`DirectUnsupported` at build time and callers keep cvxpy's path.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

__all__ = ["DirectProgram", "DirectSolution", "DirectUnsupported", "DIRECT_SOLVERS",
           "assign_parameters", "solver_failed"]

DIRECT_SOLVERS = ("CLARABEL", "HIGHS", "DAQP")
# DAQP has no cvxpy conic interface: it takes Clarabel's data (equalities and orthants only)
_COMPILED_AS = {"DAQP": "CLARABEL"}
# DAQP's exit flags (daqp.solve's docstring) as cvxpy status names
_DAQP_STATUS = {1: "optimal", 2: "optimal", -1: "infeasible", -3: "unbounded"}
_INF = 1e30  # HiGHS treats |bound| >= 1e20 as infinite; cvxpy's bounds use +-inf


def solver_failed(status: str) -> bool:
    """A solver failure (worth another solver), not an answer such as *infeasible*."""
    return not status.startswith(("optimal", "infeasible", "unbounded"))


def assign_parameters(values: Mapping[Any, Any]) -> None:
    """Write ``values`` into their cvxpy Parameters (for a solve through cvxpy itself)."""
    for parameter, value in values.items():
        parameter.value = value


class DirectUnsupported(ValueError):
    """The problem or solver cannot be re-solved directly (other cones, a QP for HiGHS ...)."""


@dataclass(frozen=True)
class DirectSolution:
    """One direct solve: cvxpy's status name, the variables' values (None unless solved)."""

    status: str  # cvxpy status string: "optimal", "optimal_inaccurate", "infeasible", ...
    values: dict[int, np.ndarray] | None  # variable id -> value (the variable's shape)
    objective: float  # optimal value incl. the constant offset (nan unless solved)
    call_ms: float  # data path and solver call [ms]
    solver_ms: float  # the time the solver reports [ms]

    @property
    def solved(self) -> bool:
        return self.status in ("optimal", "optimal_inaccurate") and self.values is not None

    def value(self, variable: Any) -> np.ndarray:
        """The value of a cvxpy ``variable`` of the problem (after a successful solve)."""
        if self.values is None:
            raise ValueError(f"no solution ({self.status})")
        if variable.id not in self.values:
            raise ValueError(f"variable {variable.name()} is not read back by the direct path")
        return self.values[variable.id]


class _CscPattern:
    """A CSC matrix whose entries come from ``tensor @ param_vec`` in a fixed pattern.

    ``tensor`` is cvxpy's condensed CSR tensor (one row per structural entry), ``indices`` /
    ``indptr`` its CSC layout. ``keep(rows, columns)`` selects entries (e.g. the upper
    triangle of ``P``) and the pattern is re-sorted by row within each column, as solvers
    expect.
    """

    def __init__(self, tensor: sp.csr_array, indices: np.ndarray, indptr: np.ndarray,
                 shape: tuple[int, int],
                 keep: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> None:
        rows, columns, entry = _entries(indices, indptr, keep)
        order = np.lexsort((rows, columns))
        self.tensor = tensor[entry[order]] if len(entry) else None
        self.shape = shape
        counts = np.bincount(columns, minlength=shape[1])
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.indices = rows[order].astype(np.int64)
        # the same pattern as int32, which HiGHS's passModel takes (built once, not per solve)
        self.indptr32 = self.indptr.astype(np.int32)
        self.indices32 = self.indices.astype(np.int32)

    def values(self, param_vec: np.ndarray) -> np.ndarray:
        if self.tensor is None:
            return np.zeros(0)
        return np.asarray(self.tensor @ param_vec, dtype=float).ravel()

    def matrix(self, data: np.ndarray) -> sp.csc_array:
        return sp.csc_array((data, self.indices, self.indptr), shape=self.shape)


def _entries(indices: np.ndarray, indptr: np.ndarray,
             keep: Callable[[np.ndarray, np.ndarray], np.ndarray] | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, column and tensor row of each structural entry of a CSC layout (``keep``: a
    mask over rows and columns)."""
    columns = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    rows = np.asarray(indices)
    entry = np.arange(len(rows))
    if keep is None:
        return rows, columns, entry
    mask = keep(rows, columns)
    return rows[mask], columns[mask], entry[mask]


class DirectProgram:
    """A DPP ``problem`` compiled once by cvxpy for ``solver`` and re-solved directly.

    ``solve(values)`` takes the parameters' values (cvxpy Parameter -> array); parameters left
    out keep their current ``.value``. The problem's own Parameter objects are not written.
    """

    def __init__(self, problem: Any, solver: str, options: Mapping[str, Any] | None = None
                 ) -> None:
        if solver not in DIRECT_SOLVERS:
            raise DirectUnsupported(f"no direct path for {solver}; known: {DIRECT_SOLVERS}")
        from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import dims_to_solver_cones

        self.solver = solver
        compiled_as = _COMPILED_AS.get(solver, solver)
        data, chain, inverse = problem.get_problem_data(compiled_as)
        self._interface = chain.reductions[-1]
        program = data["param_prob"]
        dims = data["dims"]
        if dims.soc or dims.psd or dims.exp or dims.p3d or getattr(dims, "pnd", None):
            raise DirectUnsupported("the problem has cones other than equalities and orthants")
        if program.x.boolean_idx or program.x.integer_idx:
            raise DirectUnsupported("the problem has integer variables")
        self.n = int(program.x.size)
        self.eq_rows = int(dims.zero)
        self.rows = int(dims.zero + dims.nonneg)
        self._cones = dims_to_solver_cones(dims) if compiled_as == "CLARABEL" else None
        # parameter vector layout (cvxpy's columns; the constant column holds 1)
        self._layout: list[tuple[Any, int, int]] = []
        self._base = np.zeros(int(program.total_param_size) + 1)
        for pid, col in program.param_id_to_col.items():
            if pid in program.id_to_param:
                param = program.id_to_param[pid]
                self._layout.append((param, int(col), int(program.param_id_to_size[pid])))
            else:  # the constant offset
                self._base[col] = 1.0
        # constraint data [A b] (cvxpy: A x + b in K; solvers take -A x + s = b)
        program.reduced_A.cache(keep_zeros=False)
        a_indices, a_indptr, a_shape = program.reduced_A.problem_data_index
        tensor = sp.csr_array(program.reduced_A.reduced_mat)
        n = self.n
        self._a = _CscPattern(tensor, a_indices, a_indptr, (a_shape[0], n),
                              keep=lambda r, c: c < n)
        # b is the offset column n of [A b]: its rows and their tensor rows
        self._b_rows, _, b_entry = _entries(a_indices, a_indptr, lambda r, c: c == n)
        self._b_tensor = tensor[b_entry] if len(b_entry) else None
        self._q = sp.csr_array(program.q)  # rows: q (n entries) then the offset d
        self._p: _CscPattern | None = None
        if program.P is not None and program.reduced_P.matrix_data is not None:
            program.reduced_P.cache(keep_zeros=False)
            if program.reduced_P.problem_data_index is not None:
                p_indices, p_indptr, p_shape = program.reduced_P.problem_data_index
                self._p = _CscPattern(sp.csr_array(program.reduced_P.reduced_mat), p_indices,
                                      p_indptr, p_shape, keep=lambda r, c: r <= c)
        if solver == "HIGHS" and self._p is not None and self._p.tensor is not None:
            raise DirectUnsupported("HiGHS is used for LPs only here")
        # variable bounds: parametric (a tensor) or fixed (e.g. nonneg slacks, for HiGHS)
        self._lb = None if program.lb_tensor is None else sp.csr_array(program.lb_tensor)
        self._ub = None if program.ub_tensor is None else sp.csr_array(program.ub_tensor)
        self._lb_fixed = _fixed_bounds(program.lower_bounds, self._lb)
        self._ub_fixed = _fixed_bounds(program.upper_bounds, self._ub)
        if compiled_as == "CLARABEL" and any(b is not None for b in (self._lb, self._ub,
                                                                 self._lb_fixed, self._ub_fixed)):
            raise DirectUnsupported("variable bounds reach Clarabel as constraints in cvxpy")
        self._offsets = _variable_offsets(problem, program, chain, inverse)
        self._options = dict(options or {})
        self._clarabel: Any = None  # the Clarabel solver kept for data updates
        self._clarabel_unbounded = np.zeros(0, dtype=bool)  # its rows with b = +inf
        self._highs: Any = None
        self._continuous = np.zeros(self.n, dtype=np.int32)  # HiGHS: every column continuous
        self._basis: Any = None  # HiGHS's last optimal basis, the next solve's start

    # ------------------------------------------------------------------ data
    def parameter_vector(self, values: Mapping[Any, Any]) -> np.ndarray:
        """cvxpy's flattened parameter vector for ``values`` (others: their ``.value``)."""
        vec = self._base.copy()
        given = {param.id: value for param, value in values.items()}
        for param, col, size in self._layout:
            value = given.get(param.id)
            if value is None:
                value = param.value
                if value is None:
                    raise ValueError(f"parameter {param.name()} has no value")
            arr = np.asarray(value, dtype=float)
            if arr.size != size:
                raise ValueError(f"parameter {param.name()} needs {size} values, got {arr.size}")
            vec[col : col + size] = arr.ravel(order="F")
        return vec

    def data(self, param_vec: np.ndarray) -> dict[str, Any]:
        """The solver's data for ``param_vec``: P (upper triangle), q, d, A, b, bounds."""
        qd = np.asarray(self._q @ param_vec, dtype=float).ravel()
        b = np.zeros(self.rows)
        if self._b_tensor is not None:
            b[self._b_rows] = np.asarray(self._b_tensor @ param_vec, dtype=float).ravel()
        a = self._a.matrix(-self._a.values(param_vec))
        p = None if self._p is None else self._p.matrix(self._p.values(param_vec))
        lb = self._lb_fixed if self._lb is None else np.asarray(self._lb @ param_vec).ravel()
        ub = self._ub_fixed if self._ub is None else np.asarray(self._ub @ param_vec).ravel()
        return {"P": p, "q": qd[: self.n], "d": float(qd[self.n]), "A": a, "b": b,
                "lb": lb, "ub": ub}

    # ------------------------------------------------------------------ solve
    def solve(self, values: Mapping[Any, Any]) -> DirectSolution:
        """Solve with ``values`` for the parameters (a solver failure is a status, not raised)."""
        start = time.perf_counter()
        data = self.data(self.parameter_vector(values))
        # +inf in b is a row that never binds (both solvers drop it); NaN or -inf is bad data
        b = data["b"]
        if not (np.all(np.isfinite(data["q"])) and np.all(np.isfinite(data["A"].data))
                and not np.any(np.isnan(b)) and not np.any(b == -np.inf)):
            return DirectSolution("solver_error", None, float("nan"), _ms(start), 0.0)
        if self.solver == "CLARABEL":
            status, x, objective, solver_ms = self._solve_clarabel(data)
        elif self.solver == "DAQP":
            status, x, objective, solver_ms = self._solve_daqp(data)
        else:
            status, x, objective, solver_ms = self._solve_highs(data)
        if x is None or status not in ("optimal", "optimal_inaccurate"):
            return DirectSolution(status, None, float("nan"), _ms(start), solver_ms)
        values_out = {vid: x[col : col + int(np.prod(shape, dtype=int))].reshape(shape, order="F")
                      for vid, (col, shape) in self._offsets.items()}
        return DirectSolution(status, values_out, objective + data["d"], _ms(start), solver_ms)

    def _solve_clarabel(self, data: dict[str, Any]
                        ) -> tuple[str, np.ndarray | None, float, float]:
        import clarabel

        a, b, q = data["A"], data["b"], data["q"]
        p = data["P"] if data["P"] is not None else sp.csc_array((self.n, self.n))
        solver = self._clarabel
        # Clarabel's presolve drops rows whose bound is +inf; a solver built for one set of
        # such rows is updated in place only with the same set (else it is built anew)
        unbounded = ~np.isfinite(b)
        try:
            if (solver is not None and solver.is_data_update_allowed()
                    and np.array_equal(unbounded, self._clarabel_unbounded)):
                solver.update(P=p, q=q, A=a, b=b)
            else:
                settings = self._interface.parse_solver_opts(False, dict(self._options))
                solver = clarabel.DefaultSolver(p, q, a, b, self._cones, settings)
                self._clarabel = solver
                self._clarabel_unbounded = unbounded
            solution = solver.solve()
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            self._clarabel = None
            return f"solver_error: {exc}", None, float("nan"), 0.0
        status = self._interface.STATUS_MAP.get(str(solution.status), "solver_error")
        x = np.asarray(solution.x, dtype=float) if solution.x is not None else None
        return status, x, float(solution.obj_val), float(solution.solve_time) * 1e3

    def _solve_daqp(self, data: dict[str, Any]) -> tuple[str, np.ndarray | None, float, float]:
        """DAQP on dense data: ``A x = b`` (the equality rows), ``A x <= b`` (the others; rows
        with ``b = +inf`` dropped). A singular Hessian (variables absent from the objective) is
        regularised by DAQP's own proximal iterations (its default negative ``eps_prox``)."""
        import daqp

        a, b, q = data["A"], data["b"], data["q"]
        p = data["P"]
        if p is None:
            hessian = np.zeros((self.n, self.n))
        else:
            upper = p.toarray()
            hessian = upper + upper.T - np.diag(np.diag(upper))
        keep = np.isfinite(b)
        rows = a.toarray()[keep]
        upper_b = b[keep]
        lower_b = np.full(len(upper_b), -_INF)
        sense = np.zeros(len(upper_b), dtype=np.int32)
        eq = keep[: self.eq_rows].sum()
        lower_b[:eq] = upper_b[:eq]
        sense[:eq] = 5  # equality: active and immutable (daqp's sense flags)
        started = time.perf_counter()
        try:
            x, objective, flag, _ = daqp.solve(hessian, q, rows, upper_b, lower_b, sense)
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            return f"solver_error: {exc}", None, float("nan"), _ms(started)
        solver_ms = _ms(started)
        status = _DAQP_STATUS.get(int(flag), f"solver_error: daqp exit flag {int(flag)}")
        if status != "optimal":
            return status, None, float("nan"), solver_ms
        return status, np.asarray(x, dtype=float), float(objective), solver_ms

    def _solve_highs(self, data: dict[str, Any]) -> tuple[str, np.ndarray | None, float, float]:
        import highspy as hp

        if self._highs is None:
            self._highs = hp.Highs()
            self._highs.setOptionValue("log_to_console", False)
            self._highs.setOptionValue("output_flag", False)
            for name, value in self._options.items():
                self._highs.setOptionValue(name, value)
        highs = self._highs
        a, b = data["A"], data["b"]
        row_lower = np.full(self.rows, -_INF)
        row_lower[: self.eq_rows] = b[: self.eq_rows]
        lb, ub = data["lb"], data["ub"]
        col_lower = np.full(self.n, -_INF) if lb is None else np.where(np.isfinite(lb), lb, -_INF)
        col_upper = np.full(self.n, _INF) if ub is None else np.where(np.isfinite(ub), ub, _INF)
        started = time.perf_counter()
        try:
            highs.clearSolver()
            # the array form of passModel: ~0.4 ms less per solve than filling a HighsLp
            highs.passModel(self.n, self.rows, len(a.data), int(hp.MatrixFormat.kColwise),
                            int(hp.ObjSense.kMinimize), 0.0, data["q"], col_lower, col_upper,
                            row_lower, np.minimum(b, _INF), self._a.indptr32,
                            self._a.indices32, a.data, self._continuous)
            if self._basis is not None:
                # warm start: the last optimal basis (same shape); ~0.4 ms less per solve. Only
                # the optimal value is certain to match a cold start; among equally optimal
                # points HiGHS may end on another one
                highs.setBasis(self._basis)
            highs.run()
        except (ValueError, RuntimeError) as exc:
            self._highs = self._basis = None
            return f"solver_error: {exc}", None, float("nan"), _ms(started)
        solver_ms = _ms(started)
        model_status = highs.getModelStatus()
        if model_status == hp.HighsModelStatus.kOptimal:
            self._basis = highs.getBasis()
            x = np.asarray(highs.getSolution().col_value, dtype=float)
            return "optimal", x, float(highs.getInfo().objective_function_value), solver_ms
        self._basis = None
        status = self._interface.STATUS_MAP.get(model_status.name, "solver_error")
        return status, None, float("nan"), solver_ms


def _variable_offsets(problem: Any, program: Any, chain: Any, inverse: list[Any]
                      ) -> dict[int, tuple[int, tuple[int, ...]]]:
    """Column and shape of each of ``problem``'s variables in the solver's primal vector.

    A variable with an attribute (``nonneg=True``) is replaced by a plain one of the same
    shape when the solver takes no variable bounds (cvxpy's CvxAttr2Constr); its column is
    that of the replacement. Variables reshaped by other attributes are left out.
    """
    renamed: dict[int, int] = {}
    for reduction, data in zip(chain.reductions, inverse, strict=False):
        if type(reduction).__name__ == "CvxAttr2Constr" and data:
            renamed = {old: new.id for old, new in data[0].items()}
    offsets: dict[int, tuple[int, tuple[int, ...]]] = {}
    for variable in problem.variables():
        vid = renamed.get(variable.id, variable.id)
        if vid in program.var_id_to_col and program.id_to_var[vid].shape == variable.shape:
            offsets[variable.id] = (int(program.var_id_to_col[vid]), variable.shape)
    return offsets


def _fixed_bounds(bounds: Any, tensor: Any) -> np.ndarray | None:
    """cvxpy's constant variable bounds as an array (None when absent or parametric)."""
    if tensor is not None or bounds is None:
        return None
    arr = np.asarray(bounds, dtype=float).ravel()
    return arr if arr.size else None


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3
