"""A QP solver chosen by name, with its settings and its path, and the one place that resolves them.

:func:`resolve` turns what a user asks for (an MPC mode, a solver name, settings, the direct path on
or off) into a :class:`QPSolver`: the solver's name, its settings and its path,

    "cvxpy"    problem.solve (any CVXPY QP solver; every value checked)
    "direct"   CVXPY's compiled map applied by lexmpc, OSQP updated in place (OSQP only)
    "codegen"  a CVXPYgen-generated OSQP (OSQP only)

A QPSolver builds the backend of a problem (:meth:`QPSolver.make_backend`) and solves through it
(:meth:`QPSolver.solve`), counting calls and failures; a solve never raises on a solver failure.
When a fast path cannot be built (CVXPY internals the direct path relies on have changed, or the C
code does not compile), the problem falls back to the CVXPY path with a logged notice.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import cvxpy as cp

from ..exceptions import MissingExtraError, SpecError, describe
from .backend import CvxpyBackend, QPBackend, SolveOutcome, failed
from .settings import CODEGEN_OSQP, CONVERGED_OSQP, DEFAULT_SETTINGS, REALTIME_OSQP, REFERENCE_SETTINGS
from .solvers import check_solver

log = logging.getLogger("lexmpc")

PATHS = ("cvxpy", "direct", "codegen")


@dataclass(frozen=True)
class ModeSolvers:
    """What an MPC mode asks of its QPs: the default solver, settings per solver, the fast path."""

    default: str
    settings: dict[str, dict] = field(default_factory=dict)
    fast_path: str | None = None        # "direct" or "codegen": taken with OSQP


#: the QP side of the MPC's modes (docs/realtime.md); the SQP side is lexmpc.controllers.mpc.modes
MODE_SOLVERS = {
    "default": ModeSolvers("OSQP"),
    "realtime": ModeSolvers("OSQP", {"OSQP": REALTIME_OSQP}, "direct"),
    "converged": ModeSolvers("OSQP", {"OSQP": CONVERGED_OSQP, "CLARABEL": REFERENCE_SETTINGS["CLARABEL"]}, "direct"),
    "reference": ModeSolvers("CLARABEL", dict(REFERENCE_SETTINGS)),
    "codegen": ModeSolvers("OSQP", {"OSQP": CODEGEN_OSQP}, "codegen"),
}


class QPSolver:
    """A named solver with its settings and path; solves through backends and counts what happens.

    Args:
        name: a CVXPY QP solver (``"OSQP"``, ``"CLARABEL"``, ...); uninstalled names are refused.
        settings: the solver's settings (default: :data:`lexmpc.qp.settings.DEFAULT_SETTINGS`).
        path: ``"cvxpy"``, ``"direct"`` or ``"codegen"`` (the last two for OSQP only).
        warm_start: pass CVXPY's warm start on (the cvxpy path).

    Attributes:
        calls: solves asked of this solver.
        failures: solves that failed.
    """

    def __init__(self, name: str = "OSQP", settings: dict | None = None, path: str = "cvxpy",
                 warm_start: bool = True):
        self.name = check_solver(name)
        if path not in PATHS:
            raise SpecError("path", f"unknown {path!r}; valid paths: {', '.join(PATHS)}")
        if path != "cvxpy" and self.name != "OSQP":
            raise SpecError("solver", f"the direct and generated paths exist for OSQP only, not {self.name}")
        self.path = path
        self.settings = dict(DEFAULT_SETTINGS.get(self.name, {}) if settings is None else settings)
        self.warm_start = warm_start
        self.calls = 0
        self.failures = 0
        #: the fast paths that could not be built and fell back to CVXPY, with the reason
        self.fallbacks: list[str] = []

    @property
    def key(self) -> tuple[str, str, str]:
        """What a backend built by this solver depends on: path, name and settings (a cache key)."""
        return self.path, self.name, repr(sorted(self.settings.items()))

    @property
    def direct(self) -> bool:
        """True on the direct OSQP path."""
        return self.path == "direct"

    @property
    def codegen(self) -> bool:
        """True on the generated-code path."""
        return self.path == "codegen"

    def make_backend(self, problem: cp.Problem, variables: list[cp.Variable],
                     constraints: list[cp.Constraint] | None = None, repolish: bool = False) -> QPBackend:
        """The backend of ``problem`` on this solver's path.

        Args:
            problem: the DPP problem; for the direct and codegen paths its Parameters must be valued.
            variables: the variables to check finite (cvxpy path).
            constraints: the problem's constraints in order (codegen path: its multipliers' names).
            repolish: on the cvxpy path, re-solve OSQP tightly when its polishing fails (the direct
                path always does).

        Returns:
            A :class:`lexmpc.qp.backend.QPBackend`.
        """
        try:
            if self.path == "direct":
                from .direct_osqp import DirectOSQP
                return DirectOSQP(problem, self.settings)
            if self.path == "codegen":
                from .codegen import CodegenQP
                return CodegenQP(problem, list(constraints or problem.constraints), self.settings)
        except MissingExtraError:
            raise
        except Exception as exc:          # the fast path is unavailable here: the checked path still is
            reason = f"the {self.path} path could not be built ({describe(exc)}); solving through CVXPY"
            log.warning("%s", reason)
            self.fallbacks.append(reason)
        return CvxpyBackend(problem, self.name, self.settings, variables, self.warm_start, repolish)

    def solve(self, backend: QPBackend) -> SolveOutcome:
        """Solve through ``backend``; never raises on a solver failure, counts the failures.

        Returns:
            The :class:`SolveOutcome`.
        """
        self.calls += 1
        t0 = time.perf_counter()
        try:
            out = backend.solve()
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:            # a backend must not raise; if one does, it is a failed solve
            out = failed("solver_error", t0, describe(exc))
        if not out.ok:
            self.failures += 1
            log.debug("%s failed: %s", self.name, out.reason)
        return out


def resolve(mode: str = "default", solver: str | None = None, settings: dict | None = None,
            direct: bool | None = None) -> QPSolver:
    """The QP solver of an MPC mode: the one resolution of mode + solver + settings + path.

    Args:
        mode: one of :data:`MODE_SOLVERS`.
        solver: a solver name (default: the mode's).
        settings: the solver's settings (default: the mode's for that solver, else the solver's
            defaults).
        direct: force the direct OSQP path on or off (default: the mode's path, for OSQP).

    Returns:
        The :class:`QPSolver`.
    """
    if not isinstance(mode, str) or mode not in MODE_SOLVERS:
        raise SpecError("mode", f"unknown {mode!r}; valid modes: {', '.join(MODE_SOLVERS)}")
    m = MODE_SOLVERS[mode]
    name = check_solver(m.default if solver is None else solver)
    if settings is None:
        settings = m.settings.get(name)
    if m.fast_path == "codegen":
        path = "codegen"
    elif direct is None:
        path = "direct" if m.fast_path == "direct" and name == "OSQP" else "cvxpy"
    else:
        path = "direct" if direct else "cvxpy"
    return QPSolver(name, settings, path=path)


def filter_solver() -> QPSolver:
    """The solver of the safety filters: OSQP with its default settings, on the direct path."""
    return QPSolver("OSQP", path="direct")
