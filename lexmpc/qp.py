"""Solvers chosen by name, and one checked way to solve a CVXPY problem.

Every QP of lexmpc goes through :class:`QPSolver`, which turns every way a solve can fail (an
exception, a status other than optimal, an iteration limit, non-finite values) into a
:class:`SolveOutcome` with ``ok = False`` and a reason, so callers apply their documented fallback
and count it, instead of crashing or using a bad answer.
"""
from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from .errors import SpecError

log = logging.getLogger("lexmpc")

#: per-solver settings used when the caller gives none: tolerances tight enough that the
#: first-step rows hold to about 1e-7 (OSQP polishes its solution to an exact active set). Every QP of
#: lexmpc has a known feasible point (its warm start), so OSQP's infeasibility certificates are made
#: strict: with its defaults it wrongly reported degenerate but feasible levels as infeasible.
DEFAULT_SETTINGS = {
    "OSQP": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000, "polishing": True,
             "eps_prim_inf": 1e-10, "eps_dual_inf": 1e-10},
    "CLARABEL": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
}
#: the realtime mode's OSQP: looser ADMM tolerances, the exact active set recovered by polishing
#: (lexmpc/direct.py re-solves at 1e-8 when polishing fails, so the first-step rows stay exact)
REALTIME_OSQP = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 20000, "polishing": True,
                 "eps_prim_inf": 1e-10, "eps_dual_inf": 1e-10}
#: the converged mode's OSQP (direct path): polishing recovers the exact active-set solution, so the
#: ADMM tolerance only has to be good enough for polishing to succeed (else a tight re-solve follows)
CONVERGED_OSQP = {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 50000, "polishing": True,
                  "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12}
#: tight settings of the reference mode
REFERENCE_SETTINGS = {
    "OSQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000, "polishing": True,
             "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12},
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
}


#: conic solvers that also solve QPs (quadratic objectives) through CVXPY
QP_CAPABLE_CONIC = {"CLARABEL", "SCS", "ECOS", "MOSEK", "QOCO", "CVXOPT"}


def installed_solvers() -> list[str]:
    """The installed CVXPY solvers that accept a QP (LP-only solvers such as SCIPY are left out)."""
    from cvxpy.reductions.solvers.defines import QP_SOLVERS
    return sorted(s for s in cp.installed_solvers() if s in QP_SOLVERS or s in QP_CAPABLE_CONIC)


def check_solver(name: str) -> str:
    """Return the canonical (upper-case) solver name, or raise listing the installed ones."""
    canon = str(name).upper()
    if canon not in installed_solvers():
        raise SpecError("solver", f"{name!r} is not installed; installed QP solvers: {', '.join(installed_solvers())}")
    return canon


@dataclass
class SolveOutcome:
    ok: bool
    status: str
    time: float
    reason: str = ""


class QPSolver:
    """A named CVXPY solver with its settings; ``solve(problem)`` never raises on solver failure."""

    def __init__(self, name: str = "OSQP", settings: dict | None = None, warm_start: bool = True,
                 direct: bool = False, codegen: bool = False):
        self.name = check_solver(name)
        if (direct or codegen) and self.name != "OSQP":
            raise SpecError("solver", f"the direct and generated paths exist for OSQP only, not {self.name}")
        #: solve through CVXPY's compiled parameter map applied directly (lexmpc/direct.py)
        self.direct = direct
        #: solve through a CVXPYgen-generated C solver (lexmpc/codegen.py)
        self.codegen = codegen
        self.settings = dict(DEFAULT_SETTINGS.get(self.name, {}) if settings is None else settings)
        self.warm_start = warm_start
        self.calls = 0
        self.failures = 0

    def solve(self, problem: cp.Problem, variables=(), direct=None) -> SolveOutcome:
        """Solve ``problem`` (or its :class:`lexmpc.direct.DirectOSQP`), never raising on failure."""
        self.calls += 1
        if direct is not None:
            out = direct.solve()
            if not out.ok:
                self.failures += 1
            return out
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                # CVXPY itself reads sparse Parameters through .value when it checks them; harmless
                warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY", category=RuntimeWarning)
                # an inaccurate solve is reported through the status below, and counted
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                problem.solve(solver=self.name, warm_start=self.warm_start, **self.settings)
            status = problem.status
        except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
            return self._failed("solver_error", t0, str(exc))
        elapsed = time.perf_counter() - t0
        if status != cp.OPTIMAL:
            # optimal_inaccurate counts as a failure: the rows would not hold to tolerance
            return self._failed(status, t0, f"status {status}")
        for v in variables:
            if v.value is None or not np.all(np.isfinite(v.value)):
                return self._failed("non_finite", t0, "non-finite solution")
        return SolveOutcome(True, status, elapsed)

    def _failed(self, status, t0, reason) -> SolveOutcome:
        self.failures += 1
        log.debug("%s failed: %s", self.name, reason)
        return SolveOutcome(False, status, time.perf_counter() - t0, reason)
