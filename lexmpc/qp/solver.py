"""A QP solver chosen by name, with its settings and its path, and the one place that resolves them.

:func:`resolve` turns what a user asks for (an MPC mode, a solver name, settings, the direct path on
or off) into a :class:`QPSolver`: the solver's name, its settings and its path,

    "cvxpy"    problem.solve (any CVXPY QP solver; every value checked)
    "direct"   CVXPY's compiled map applied by lexmpc, OSQP updated in place (OSQP only)
    "codegen"  a CVXPYgen-generated OSQP (OSQP only)
    "dense"    a dense QP formed in numpy, the solver called directly (DAQP, PROXQP; the condensed
               level QPs of lexmpc/controllers/mpc/condensed_qp.py)

and whether the MPC's levels solve the sparse QP (states and inputs) or the condensed one (inputs
only, :func:`uses_condensed`): the direct and codegen paths take the sparse QP, the dense path the
condensed one, the cvxpy path either.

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
import numpy as np

from ..exceptions import MissingExtraError, SpecError, describe, did_you_mean
from .backend import CvxpyBackend, QPBackend, SolveOutcome, failed
from .dense import DENSE_SOLVERS, DenseBackend, DenseQP
from .settings import (
    CODEGEN_OSQP,
    CONVERGED_OSQP,
    DEFAULT_MPC_OSQP,
    DEFAULT_SETTINGS,
    DENSE_SETTINGS,
    REALTIME_OSQP,
    REFERENCE_SETTINGS,
)
from .solvers import check_solver

log = logging.getLogger("lexmpc")

PATHS = ("cvxpy", "direct", "codegen", "dense")
#: the solver of the condensed QP when none is named, in every mode
CONDENSED_DEFAULT = "DAQP"
#: the largest N nu for which a mode that condenses by default does: at N = 100 on the case study
#: (N nu = 300) a condensed level QP takes 3.7 ms against 9.3 ms for the sparse one on the direct OSQP
#: path (python3 scripts/condensed_qp_bench.py, DAQP on a working set of the rows, lexmpc/qp/dense.py);
#: above it the dense Cholesky factorization grows as (N nu)^3 and nothing was measured
CONDENSED_MAX_INPUTS = 300


@dataclass(frozen=True)
class ModeSolvers:
    """What an MPC mode asks of its QPs: the default solver of the sparse QP, settings per solver,
    the fast path, and whether the levels solve the condensed QP by default.
    """

    default: str
    settings: dict[str, dict] = field(default_factory=dict)
    fast_path: str | None = None        # "direct" or "codegen": taken with OSQP (the sparse QP)
    condensed: bool = False             # the condensed QP by default, DAQP on the dense path


#: the QP side of the MPC's modes (docs/realtime.md); the SQP side is lexmpc.controllers.mpc.modes.
#: With a fast path, the condensed QP takes the dense path with DAQP or PROXQP.
MODE_SOLVERS = {
    "default": ModeSolvers("OSQP", {"OSQP": DEFAULT_MPC_OSQP}, condensed=True),
    "realtime": ModeSolvers("OSQP", {"OSQP": REALTIME_OSQP}, "direct", condensed=True),
    "converged": ModeSolvers("OSQP", {"OSQP": CONVERGED_OSQP, "CLARABEL": REFERENCE_SETTINGS["CLARABEL"]}, "direct",
                             condensed=True),
    "reference": ModeSolvers("CLARABEL", dict(REFERENCE_SETTINGS)),
    "codegen": ModeSolvers("OSQP", {"OSQP": CODEGEN_OSQP}, "codegen"),
    "rti": ModeSolvers("OSQP", {"OSQP": REALTIME_OSQP}, "direct", condensed=True),
}


class QPSolver:
    """A named solver with its settings and path; solves through backends and counts what happens.

    Args:
        name: a CVXPY QP solver (``"OSQP"``, ``"CLARABEL"``, ...); uninstalled names are refused.
        settings: the solver's settings (default: :data:`lexmpc.qp.settings.DEFAULT_SETTINGS`, on the
            dense path :data:`lexmpc.qp.settings.DENSE_SETTINGS`).
        path: ``"cvxpy"``, ``"direct"``, ``"codegen"`` (these two for OSQP only) or ``"dense"`` (DAQP
            or PROXQP).
        warm_start: pass CVXPY's warm start on (the cvxpy path).

    Attributes:
        calls: solves asked of this solver.
        failures: solves that failed.
    """

    def __init__(self, name: str = "OSQP", settings: dict | None = None, path: str = "cvxpy",
                 warm_start: bool = True):
        self.name = check_solver(name)
        if path not in PATHS:
            raise SpecError("path", f"unknown {path!r}{did_you_mean(path, PATHS)}; valid paths: {', '.join(PATHS)}")
        if path == "dense" and self.name not in DENSE_SOLVERS:
            raise SpecError("solver", f"the dense path exists for {' and '.join(DENSE_SOLVERS)} only, not {self.name}")
        if path in ("direct", "codegen") and self.name != "OSQP":
            raise SpecError("solver", f"the direct and generated paths exist for OSQP only, not {self.name}")
        self.path = path
        table = DENSE_SETTINGS if path == "dense" else DEFAULT_SETTINGS
        self.settings = dict(table.get(self.name, {}) if settings is None else settings)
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

    @property
    def dense(self) -> bool:
        """True on the dense path."""
        return self.path == "dense"

    def make_backend(self, problem: cp.Problem | DenseQP, variables: list[cp.Variable],
                     constraints: list[cp.Constraint] | None = None, repolish: bool = False) -> QPBackend:
        """The backend of ``problem`` on this solver's path.

        Args:
            problem: the DPP problem; for the direct and codegen paths its Parameters must be valued;
                on the dense path a :class:`lexmpc.qp.dense.DenseQP`.
            variables: the variables to check finite (cvxpy path).
            constraints: the problem's constraints in order (codegen path: its multipliers' names).
            repolish: on the cvxpy path, re-solve OSQP tightly when its polishing fails (the direct
                path always does).

        Returns:
            A :class:`lexmpc.qp.backend.QPBackend`.
        """
        if isinstance(problem, DenseQP) or self.path == "dense":
            if not (isinstance(problem, DenseQP) and self.path == "dense"):
                raise SpecError("path", f"a DenseQP is solved on the dense path, a CVXPY problem on the others "
                                        f"(this solver's path: {self.path!r})")
            return DenseBackend(problem, self.name, self.settings)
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


def uses_condensed(mode: str = "default", solver: str | None = None, direct: bool | None = None,
                   condensed: bool | None = None, inputs: int | None = None) -> bool:
    """Whether an MPC mode's levels solve the condensed QP (inputs only) rather than the sparse one.

    ``condensed`` when given; else the mode's default (the realtime and converged modes condense),
    unless ``direct`` is given (the direct OSQP path, or its checked counterpart), a solver without a
    dense path is named, or the horizon has more than :data:`CONDENSED_MAX_INPUTS` inputs (N nu):
    the dense QP's cost grows with (N nu)^2 to ^3, the sparse one's with N (measured by ``lexmpc
    bench``: at N = 100 on the case study the sparse QP is the faster).

    Args:
        mode: one of :data:`MODE_SOLVERS`.
        solver: a solver name, or None.
        direct: the direct OSQP path forced on or off, or None.
        condensed: True, False, or None (the mode's default).
        inputs: N nu of the horizon, when known.

    Returns:
        True for the condensed QP.
    """
    if condensed is not None:
        if not isinstance(condensed, bool | np.bool_):
            raise SpecError("condensed", f"must be true or false (or None: the mode's default), got {condensed!r}")
        return bool(condensed)
    if not isinstance(mode, str) or mode not in MODE_SOLVERS:
        raise SpecError("mode", f"unknown {mode!r}{did_you_mean(mode, MODE_SOLVERS)}; "
                                f"valid modes: {', '.join(MODE_SOLVERS)}")
    if not MODE_SOLVERS[mode].condensed or direct is not None:
        return False
    if inputs is not None and inputs > CONDENSED_MAX_INPUTS:
        return False
    return solver is None or check_solver(solver) in DENSE_SOLVERS


def resolve(mode: str = "default", solver: str | None = None, settings: dict | None = None,
            direct: bool | None = None, condensed: bool | None = None, inputs: int | None = None) -> QPSolver:
    """The QP solver of an MPC mode: the one resolution of mode + solver + settings + path.

    The path: the mode's codegen path; else ``direct`` when given (the direct path or cvxpy); else
    for the condensed QP the dense path with DAQP or PROXQP in a mode with a fast path (cvxpy
    otherwise), for the sparse QP the mode's direct path with OSQP (cvxpy otherwise). The condensed
    QP's solver is DAQP when none is named (:data:`CONDENSED_DEFAULT`).

    Args:
        mode: one of :data:`MODE_SOLVERS`.
        solver: a solver name (default: the mode's).
        settings: the solver's settings (default: the mode's for that solver, else the solver's
            defaults, on the dense path :data:`lexmpc.qp.settings.DENSE_SETTINGS`).
        direct: force the direct OSQP path on or off (default: the mode's path, for OSQP).
        condensed: the condensed QP on or off (default: the mode's, :func:`uses_condensed`); it is
            refused on the sparse-only direct and codegen paths.
        inputs: N nu of the horizon (the default choice of the QP's form depends on it).

    Returns:
        The :class:`QPSolver`.
    """
    if not isinstance(mode, str) or mode not in MODE_SOLVERS:
        raise SpecError("mode", f"unknown {mode!r}{did_you_mean(mode, MODE_SOLVERS)}; "
                                f"valid modes: {', '.join(MODE_SOLVERS)}")
    m = MODE_SOLVERS[mode]
    reduced = uses_condensed(mode, solver, direct, condensed, inputs)
    name = check_solver((CONDENSED_DEFAULT if reduced else m.default) if solver is None else solver)
    if settings is None:
        settings = m.settings.get(name)
    if m.fast_path == "codegen":
        path = "codegen"
    elif direct is not None:
        path = "direct" if direct else "cvxpy"
    elif reduced:
        path = "dense" if name in DENSE_SOLVERS else "cvxpy"
    else:
        path = "direct" if m.fast_path == "direct" and name == "OSQP" else "cvxpy"
    if reduced and path in ("direct", "codegen"):
        raise SpecError("condensed", f"the {path} path solves the sparse QP only; the condensed QP takes the "
                                     f"dense path ({' or '.join(DENSE_SOLVERS)}) or the cvxpy path: give "
                                     f"condensed=False{', or direct=False' if path == 'direct' else ''}")
    return QPSolver(name, settings, path=path)


def filter_solver() -> QPSolver:
    """The solver of the safety filters: OSQP with its default settings, on the direct path."""
    return QPSolver("OSQP", path="direct")
