"""The interval pre-filter's LP over the per-step changes of speed and offset (HiGHS), built
once per horizon; each check changes only bounds."""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = ["horizon_lp", "lp_rows", "quiet_stdout"]

log = logging.getLogger(__name__)


@lru_cache(maxsize=64)
def lp_rows(horizon: int) -> np.ndarray:
    """Terminal rows over the per-step changes [dv_0..dv_{N-1}, dn_0..dn_{N-1}] (4 x 2N).

    The variables are ``dv_k = a_k * dt`` [m/s] and ``dn_k = u_k * dt`` [m], so the model
    depends on the horizon only and one model per N serves every step length.
    """
    rows = np.zeros((4, 2 * horizon))
    rows[0, :horizon] = 1.0  # v_N - v0 <= speed_upper - v0
    rows[1, :horizon] = -1.0  # v0 - v_N <= v0 - speed_lower
    rows[2, horizon:] = 1.0  # n_N - n0 <= corridor_hi - n0
    rows[3, horizon:] = -1.0  # n0 - n_N <= n0 - corridor_lo
    rows.setflags(write=False)
    return rows


_BANNER_LOCK = threading.Lock()
_banner_done = False


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Mute fd 1 the first time it is used in a process: HiGHS prints a banner to fd 1 when
    its first instance is made, which would end up in the middle of CLI output."""
    global _banner_done
    with _BANNER_LOCK:
        done = _banner_done
    if done:
        yield
        return
    with _BANNER_LOCK:
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "w") as devnull:
                os.dup2(devnull.fileno(), 1)
                yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            _banner_done = True


def _new_highs() -> Any:
    """A silent ``highspy.Highs`` (see :func:`quiet_stdout`)."""
    import highspy

    with quiet_stdout():
        highs = highspy.Highs()
    highs.setOptionValue("output_flag", False)
    # stricter than the 1e-7 default, so an LP-feasible set passes a closed-form check at 1e-7
    highs.setOptionValue("primal_feasibility_tolerance", 1e-9)
    return highs


class _HorizonLP:
    """The feasibility LP for one horizon N, built once; each check changes only bounds."""

    def __init__(self, horizon: int) -> None:
        import highspy
        import scipy.sparse as sparse

        self.horizon = horizon
        self._inf = highspy.kHighsInf
        self._status = highspy.HighsModelStatus
        self._highs = _new_highs()
        cols = 2 * horizon
        matrix = sparse.csc_matrix(lp_rows(horizon))
        lp = highspy.HighsLp()
        lp.num_col_ = cols
        lp.num_row_ = 4
        lp.col_cost_ = np.zeros(cols)
        lp.col_lower_ = np.zeros(cols)
        lp.col_upper_ = np.zeros(cols)
        lp.row_lower_ = np.full(4, -self._inf)
        lp.row_upper_ = np.zeros(4)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = matrix.indptr
        lp.a_matrix_.index_ = matrix.indices
        lp.a_matrix_.value_ = matrix.data
        self._highs.passModel(lp)
        self._cols = np.arange(cols, dtype=np.int32)
        self._rows = np.arange(4, dtype=np.int32)
        self._row_lower = np.full(4, -self._inf)
        self._lock = threading.Lock()

    def solve(self, col_lower: np.ndarray, col_upper: np.ndarray,
              row_upper: np.ndarray) -> tuple[bool, str]:
        with self._lock:
            highs = self._highs
            highs.changeColsBounds(len(self._cols), self._cols, col_lower, col_upper)
            highs.changeRowsBounds(4, self._rows, self._row_lower, row_upper)
            highs.clearSolver()
            highs.run()
            status = highs.getModelStatus()
            return status == self._status.kOptimal, highs.modelStatusToString(status)


@lru_cache(maxsize=64)
def horizon_lp(horizon: int) -> _HorizonLP | None:
    try:
        return _HorizonLP(horizon)
    except ImportError:
        log.info("highspy is not installed; the feasibility LP uses scipy.optimize.linprog")
        return None
