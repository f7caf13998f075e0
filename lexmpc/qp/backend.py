"""One protocol for every way lexmpc solves a DPP problem, and the plain CVXPY way.

A :class:`QPBackend` takes Parameter values, solves, and reads variables and multipliers back. Three
implement it: :class:`CvxpyBackend` (``problem.solve``: every value checked by CVXPY, any CVXPY QP
solver), :class:`lexmpc.qp.direct_osqp.DirectOSQP` (CVXPY's compiled map applied by lexmpc, OSQP
updated in place) and :class:`lexmpc.qp.codegen.CodegenQP` (a CVXPYgen-generated C solver). A solve
never raises on a solver failure: every way it can fail (any exception of the solver or of CVXPY, a
status other than optimal, non-finite data or solution) ends in a :class:`SolveOutcome` with
``ok = False``, the status and the exception's type and message. The one exception that passes is
an interruption: OSQP catches Ctrl-C inside a solve and returns "interrupted"; the backends raise
``KeyboardInterrupt`` for it, so the run stops instead of counting a failure.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any, Protocol

import cvxpy as cp
import numpy as np

from ..exceptions import describe
from .block_parameter import BlockParameter


@dataclass
class SolveOutcome:
    """How one solve went.

    Attributes:
        ok: the solution can be used (optimal and finite).
        status: the solver's status (``"optimal"`` when ok).
        time: wall time of the solve [s].
        reason: why it failed (empty when ok).
    """

    ok: bool
    status: str
    time: float
    reason: str = ""


class QPBackend(Protocol):
    """What a solver path offers: write Parameter values, solve, read the solution back."""

    def set(self, param: cp.Parameter, value: Any) -> None:
        """Give a (dense) Parameter its value for the next solve."""

    def set_block(self, block: BlockParameter, blocks: np.ndarray) -> None:
        """Give a block-sparse Parameter its blocks (count, a, b) for the next solve."""

    def solve(self) -> SolveOutcome:
        """Solve with the values set; never raises on a solver failure."""

    def value(self, var: cp.Variable) -> np.ndarray:
        """The value of a variable at the last successful solve."""

    def dual(self, constraint: cp.Constraint) -> np.ndarray | None:
        """The multiplier of a constraint at the last successful solve (>= 0 for <= rows)."""


def failed(status: str, t0: float, reason: str) -> SolveOutcome:
    """A failed outcome, timed from ``t0`` (``time.perf_counter()``)."""
    return SolveOutcome(False, status, time.perf_counter() - t0, reason)


#: the tolerance of the re-solve after OSQP's polishing failed (``repolish``)
REPOLISH_EPS = 1e-9


def _osqp_polished(problem: cp.Problem) -> bool:
    """Did OSQP's polishing succeed in the last solve of ``problem``? (True when it cannot tell.)"""
    try:
        stats: Any = problem.solver_stats.extra_stats      # OSQP's results object
        return int(stats.info.status_polish) == 1
    except (AttributeError, TypeError, ValueError):
        return True


def _osqp_interrupted(problem: cp.Problem) -> bool:
    """Did OSQP stop its last solve of ``problem`` on Ctrl-C? (CVXPY reports it as a solver error.)"""
    cache = getattr(problem, "_solver_cache", None) or {}
    entry = cache.get("OSQP")
    try:
        return entry is not None and str(entry[2].info.status) == "interrupted"
    except (AttributeError, IndexError, TypeError):
        return False


class CvxpyBackend:
    """``problem.solve`` with a named solver and its settings; values checked by CVXPY.

    Args:
        problem: the DPP problem.
        solver: the CVXPY solver name.
        settings: the solver's keyword settings.
        variables: the variables checked finite after a solve.
        warm_start: pass CVXPY's warm start on.
        repolish: when OSQP's polishing fails, solve again tightly from its answer (as the direct path
            always does), so that the rows hold to about 1e-9 rather than to eps.
    """

    def __init__(self, problem: cp.Problem, solver: str, settings: dict, variables: list[cp.Variable],
                 warm_start: bool = True, repolish: bool = False):
        self.problem, self.solver, self.settings = problem, solver, settings
        self.variables, self.warm_start = variables, warm_start
        self.repolish = repolish and solver == "OSQP" and bool(settings.get("polishing"))
        self.repolished = 0            # solves whose polishing failed and were re-solved tightly

    def set(self, param: cp.Parameter, value: Any) -> None:
        """``param.value = value`` (CVXPY checks shape and sign)."""
        param.value = value

    def set_block(self, block: BlockParameter, blocks: np.ndarray) -> None:
        """The block-sparse value, through ``value_sparse``."""
        block.set(blocks)

    def solve(self) -> SolveOutcome:
        """``problem.solve``; an exception, a status other than optimal or a non-finite value fails."""
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                # CVXPY itself reads sparse Parameters through .value when it checks them; harmless
                warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY", category=RuntimeWarning)
                # an inaccurate solve is reported through the status below, and counted
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=self.solver, warm_start=self.warm_start, **self.settings)
                if self.repolish and self.problem.status == cp.OPTIMAL and not _osqp_polished(self.problem):
                    self.problem.solve(solver=self.solver, warm_start=True,
                                       **{**self.settings, "eps_abs": REPOLISH_EPS, "eps_rel": REPOLISH_EPS})
                    self.repolished += 1
            status = self.problem.status
        except cp.error.SolverError as exc:
            if self.solver == "OSQP" and _osqp_interrupted(self.problem):
                raise KeyboardInterrupt("the QP solve was interrupted") from None
            return failed("solver_error", t0, describe(exc))
        except Exception as exc:            # anything CVXPY or a solver raises is a failed solve
            return failed("solver_error", t0, describe(exc))
        elapsed = time.perf_counter() - t0
        if status != cp.OPTIMAL:
            # optimal_inaccurate counts as a failure: the rows would not hold to tolerance
            return failed(str(status), t0, f"status {status}")
        for v in self.variables:
            if v.value is None or not np.all(np.isfinite(v.value)):
                return failed("non_finite", t0, "non-finite solution")
        return SolveOutcome(True, str(status), elapsed)

    def value(self, var: cp.Variable) -> np.ndarray:
        """``var.value``."""
        return np.asarray(var.value)

    def dual(self, constraint: cp.Constraint) -> np.ndarray | None:
        """``constraint.dual_value``."""
        return None if constraint.dual_value is None else np.asarray(constraint.dual_value)
