"""The dense path: a small dense QP handed to a dense solver (DAQP or PROXQP) directly.

A :class:`DenseQP` holds the problem in the form of the dense solvers,

    min  1/2 z^T H z + q^T z   s.t.   lower <= (z[:nb], C z) <= upper

(simple bounds on the first ``nb`` variables, then general two-sided rows; infinite bounds are no
bounds), filled in place by its owner (the condensed level QP,
lexmpc/controllers/mpc/condensed_qp.py). :class:`DenseBackend` solves it and reads values and
multipliers back through the handles of the same problem's CVXPY form: a variable names a slice of
z, a constraint a slice of the rows of C. DAQP (a dual active-set method) solves it exactly on its
active set; PROXQP (a proximal augmented Lagrangian) to its tolerance. Like every backend it never
raises on a solver failure.

:meth:`DenseBackend.prepare` factorizes a Hessian before the rest of the data exist (the real-time
iteration knows H before the state is measured, lexmpc/controllers/mpc/condensed_qp.py): the next
solve whose H equals it skips the factorization (DAQP's ``Model`` set up on it, or the Cholesky factor
of the least-distance form), and any other H is solved as usual.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..exceptions import SolverError, describe
from .backend import SolveOutcome, failed
from .block_parameter import BlockParameter
from .least_distance import solve_by_row_generation, within_bounds

#: the solvers of the dense path
DENSE_SOLVERS = ("DAQP", "PROXQP")

#: from this many variables a DAQP solve first tries the QP on a working set of its rows without its
#: simple bounds, reduced to a least-distance problem of the size of that set (lexmpc/qp/least_distance.py),
#: and keeps the answer when it breaks no row and no bound: on the Panda's level QPs (176 variables,
#: 5-6 rows) 0.36 ms against 1.2-2.3 ms for DAQP on the whole QP, equal to 2e-14; the working set is
#: at most a quarter of the variables
ROWS_ONLY_FROM = 100
#: with nothing active before, the working set of the rows starts with the first rows (the level QP
#: puts its terminal and first-step rows first, lexmpc/controllers/mpc/condensed_qp.py); any row the
#: working set's optimum breaks joins it
START_ROWS = 16

#: DAQP's exit flags other than 1 (optimal), as statuses
DAQP_EXITS = {2: "soft_optimal", -1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration_limit",
              -5: "nonconvex", -6: "overdetermined_initial_active_set"}


@dataclass
class DenseQP:
    """A dense QP: min 1/2 z^T H z + q^T z s.t. lower <= (z[:nb], C z) <= upper.

    Attributes:
        H: the Hessian (n, n), positive definite.
        q: the linear term (n,).
        C: the general rows (m, n).
        lower: lower bounds of z[:nb], then of the rows of C (-inf: none), (nb + m,).
        upper: upper bounds, likewise (inf: none).
        nb: the number of simple bounds (on the first nb variables).
        variables: {id of a CVXPY variable: its slice of z}.
        rows: {id of a CVXPY constraint: its slice of the rows of C}.
    """

    H: np.ndarray
    q: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    nb: int
    variables: dict[int, slice] = field(default_factory=dict)
    rows: dict[int, slice] = field(default_factory=dict)

    def finite(self) -> bool:
        """H, q and C are finite and no bound is NaN (a bound may be infinite on its own side).

        Checked through sums (one pass each, no temporaries): a NaN or an infinity propagates, and
        data so large that a finite sum overflows are bad data too.
        """
        return bool(np.isfinite(np.sum(self.H)) and np.isfinite(np.sum(self.q)) and np.isfinite(np.sum(self.C))
                    and not np.isnan(np.sum(self.lower)) and not np.isnan(np.sum(self.upper)))


class DenseBackend:
    """A :class:`DenseQP` solved by DAQP or PROXQP (a :class:`lexmpc.qp.QPBackend`).

    Its data are the DenseQP's arrays, written by their owner before each solve: :meth:`set` and
    :meth:`set_block` (Parameters of a CVXPY problem) do not apply here and raise.

    Args:
        problem: the dense QP.
        solver: ``"DAQP"`` or ``"PROXQP"``.
        settings: the solver's keyword settings.
    """

    def __init__(self, problem: DenseQP, solver: str, settings: dict | None = None):
        if solver not in DENSE_SOLVERS:
            raise SolverError(f"DenseBackend: the dense path takes {' or '.join(DENSE_SOLVERS)}, not {solver}")
        self.problem, self.solver, self.settings = problem, solver, dict(settings or {})
        self.z: np.ndarray | None = None
        self.lam: np.ndarray | None = None      # multipliers of the rows of C (>= 0 at an active upper bound)
        self.iterations = 0
        #: solves answered without the simple bounds (lexmpc/qp/least_distance.py)
        self.rows_only = 0
        #: the rows active at the last solve (where the next one's working set starts), and their count
        self._active: np.ndarray | None = None
        self._m = 0
        #: (H, DAQP's model set up on it, or H's Cholesky factor) from :meth:`prepare`, used once
        self._prepared: tuple[np.ndarray, Any] | None = None
        #: solves that used a prepared factorization
        self.prepared_solves = 0

    def prepare(self, H: np.ndarray) -> None:
        """Factorize ``H`` now, for the next solve if its Hessian equals H then (module docstring).

        DAQP on the whole QP: its ``Model`` set up on H with the problem's present rows and no bounds
        (the solve's rows and bounds replace them); from :data:`ROWS_ONLY_FROM` variables: H's Cholesky
        factor. Never raises: a factorization that fails, or a model that does not take the solve's
        data, leaves that solve to factorize as usual.
        """
        self._prepared = None
        if self.solver != "DAQP":
            return
        H = np.array(H, float)
        try:
            if H.shape[0] >= ROWS_ONLY_FROM:
                from scipy.linalg import cholesky
                self._prepared = (H, cholesky(H, lower=True, check_finite=False))
            else:
                import daqp
                p = self.problem
                model = daqp.Model()              # no bound yet: the solve's rows and bounds replace them
                free = np.full(p.upper.shape, np.inf)
                exitflag, _ = model.setup(H, p.q, p.C, free, -free)
                if exitflag >= 0:
                    model.settings = {**model.settings, **self.settings}
                    self._prepared = (H, model)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception:
            self._prepared = None

    def set(self, param: Any, value: Any) -> None:
        """Not on the dense path (its data are the DenseQP's arrays)."""
        raise SolverError("DenseBackend.set: the dense path takes its data through its DenseQP")

    def set_block(self, block: BlockParameter, blocks: np.ndarray) -> None:
        """Not on the dense path (its data are the DenseQP's arrays)."""
        raise SolverError("DenseBackend.set_block: the dense path takes its data through its DenseQP")

    def solve(self) -> SolveOutcome:
        """Solve the DenseQP as it is now; any exception, exit other than optimal, or non-finite data
        or solution is a failed outcome.
        """
        t0 = time.perf_counter()
        self.z = self.lam = None
        try:
            if not self.problem.finite():
                return failed("bad_data", t0, "the dense QP's data are not finite")
            solve = self._daqp if self.solver == "DAQP" else self._proxqp
            status, z, lam = solve()
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:
            return failed("solver_error", t0, describe(exc))
        if status != "optimal":
            return failed(status, t0, f"{self.solver}: {status}")
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(lam))):
            return failed("non_finite", t0, f"{self.solver} returned a non-finite solution")
        self.z, self.lam = z, lam
        return SolveOutcome(True, "optimal", time.perf_counter() - t0)

    def _daqp(self) -> tuple[str, np.ndarray, np.ndarray]:
        import daqp
        p = self.problem
        n, m = p.q.size, p.C.shape[0]
        prepared, self._prepared = self._prepared, None
        if prepared is not None and not np.array_equal(prepared[0], p.H):
            prepared = None
        if n >= ROWS_ONLY_FROM:
            start = self._active if self._active is not None and self._active.size and self._m == m \
                else np.arange(min(m, START_ROWS))
            status, z, lam = solve_by_row_generation(p.H, p.q, p.C, p.lower[p.nb:], p.upper[p.nb:], start,
                                                     self.settings, max_rows=n // 4,
                                                     factor=None if prepared is None else prepared[1])
            self.prepared_solves += prepared is not None
            if status == "optimal" and z is not None and lam is not None \
                    and within_bounds(z[:p.nb], p.lower[:p.nb], p.upper[:p.nb]):
                self.iterations, self.rows_only = 0, self.rows_only + 1
                self._active, self._m = np.nonzero(lam)[0], m
                return status, z, lam
        model = prepared[1] if prepared is not None and n < ROWS_ONLY_FROM else None
        if model is not None and model.update(f=p.q, A=p.C, bupper=p.upper, blower=p.lower) >= 0:
            x, _, exitflag, info = model.solve()
            self.prepared_solves += 1
        else:
            x, _, exitflag, info = daqp.solve(p.H, p.q, p.C, p.upper, p.lower, **self.settings)
        self.iterations = int(info.get("iterations", 0))
        status = "optimal" if exitflag == 1 else DAQP_EXITS.get(int(exitflag), f"exitflag_{int(exitflag)}")
        lam = np.asarray(info["lam"], float)[p.nb:]
        self._active, self._m = np.nonzero(lam)[0], m
        return status, np.asarray(x, float), lam

    def _proxqp(self) -> tuple[str, np.ndarray, np.ndarray]:
        from proxsuite import proxqp
        p = self.problem
        n = p.q.size
        # the simple bounds as the first rows: PROXQP's box takes every variable or none
        C = np.vstack([np.eye(p.nb, n), p.C])
        qp = proxqp.dense.QP(n, 0, C.shape[0])
        for key, value in self.settings.items():          # the QP object takes every setting by name
            setattr(qp.settings, key, value)
        qp.init(p.H, p.q, np.zeros((0, n)), np.zeros(0), C, p.lower, p.upper)
        qp.solve()
        res = qp.results
        self.iterations = int(res.info.iter)
        solved = res.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
        status = "optimal" if solved else str(res.info.status).rsplit(".", 1)[-1].removeprefix("PROXQP_").lower()
        return status, np.asarray(res.x, float), np.asarray(res.z, float)[p.nb:]

    def value(self, var: Any) -> np.ndarray:
        """A variable's value (its slice of z) at the last successful solve."""
        if self.z is None:
            raise SolverError("DenseBackend.value: no successful solve to read")
        return self.z[self.problem.variables[var.id]]

    def dual(self, constraint: Any) -> np.ndarray:
        """The multipliers of a constraint's rows (>= 0 for <= rows) at the last successful solve."""
        if self.lam is None:
            raise SolverError("DenseBackend.dual: no successful solve to read")
        return self.lam[self.problem.rows[constraint.id]]
