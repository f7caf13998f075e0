"""The pointwise hierarchical CLF-QP (14)-(15) (Basso & Pettersen), one DPP problem per level.

    level 1:   min_u  |u - u_ref|^2 + sum_j nu_j delta_j^2
               s.t.   L_f V_i + L_g V_i u + sigma_i <= 0          i in I_1
                      L_f V_j + L_g V_j u + sigma_j <= delta_j    j in J_1
                      u in U
    level p:   the CLF rows of I_1 replaced by the priority rows (16) for i in I_p, J_p = level p+1.

u_ref is the paper's 0 (``reference="zero"``: min u^T u, which fights gravity), the gravity-compensating
input G(q) (``"gravity"``) or the nominal law's input kappa(x) (``"nominal"``). With input rates
(lexmpc/controllers/rates.py) the cost adds |u - u_prev|_W^2 / dt and u stays within the rate bounds
of the previous input; where level 1's CLF rows cannot be met within them, they are relaxed to the
least violation (``LevelReport.rate_conflict``).

Each level's problem is built once and solved again at every step: with DAQP (the default) as the
dense QP of z = (u, delta),

    min 1/2 z^T H z + q^T z,   H = 2 diag(1 + s^2, nu_j),   q = -2 (u_ref + s r, 0),
    s.t. [G_h 0; G_s -I] z <= [h_h; h_s],   max(u_min, lo) <= u <= min(u_max, hi)

handed to DAQP directly (lexmpc/qp/dense.py; its active set is exact, so the CLF and priority rows
hold to round-off); with any other solver as the DPP CVXPY problem with Parameters for its rows,
through ``problem.solve`` (PROXQP too: at the dense path's 1e-12 it failed at 8 of 10 random
rate-bounded states of the case study, 6 of them at its iteration limit).
Fallbacks (documented): a failed level p >= 2 keeps u*_{p-1}; a failed level 1 uses the nominal
law (clipped to U). Each is logged in the step's status and counted. With joint limits
(``barriers``, :class:`lexmpc.limits.JointLimits`) their rows come first at every level, above all
tasks; a level-1 failure (for example a task that pulls beyond a limit) then gives the nominal input
passed through the safety filter (:class:`lexmpc.limits.SafetyFilter`), the input nearest to it that
meets the barrier rows.
"""

from __future__ import annotations

import time
from typing import Any

import cvxpy as cp
import numpy as np

from ..exceptions import SpecError, describe, did_you_mean
from ..limits.joint_limits import JointLimits
from ..limits.safety_filter import MEETS_TOL, FilterOutcome, SafetyFilter
from ..model.system import System
from ..qp import QPBackend, QPSolver, SolveOutcome, input_box
from ..qp.backend import failed
from ..qp.dense import DenseQP
from ..qp.solvers import check_solver
from ..tasks.binding import check_outputs_once
from ..tasks.hierarchy import Hierarchy
from ..tasks.references import References
from ..tasks.taskspace import TaskSpace
from ..validation import finite_vector
from .base import (
    Controller,
    Fallback,
    FallbackKind,
    LevelReport,
    Status,
    StepResult,
    check_binding,
    check_references,
    check_time,
    clip_to_bounds,
    gravity_fallback,
)
from .nominal import MinNormLaw
from .rates import InputMemory, InputRates, StepRates
from .registry import POINTWISE_REFERENCES
from .rows import FirstStepRows, first_step_rows


class PointwiseLevel:
    """The DPP problem of one level: variables u, delta; Parameters G_h, h_h, G_s, h_s (and u_ref, the
    rate terms s, r and the rate box lo, hi when used).

    Args:
        nu: the number of inputs.
        n_hard: the number of hard rows.
        slack_weights: nu_j of the soft rows (one per soft row; none below the last level).
        u_min: lower input bounds.
        u_max: upper input bounds.
        reference: the cost pulls towards a Parameter u_ref (else towards 0, the paper's).
        rates: the input rates, or None.
    """

    def __init__(self, nu: int, n_hard: int, slack_weights: np.ndarray, u_min: np.ndarray, u_max: np.ndarray,
                 reference: bool = False, rates: InputRates | None = None):
        n_soft = len(slack_weights)
        self.u = cp.Variable(nu, name="u")
        self.Gh = cp.Parameter((n_hard, nu), name="Gh")
        self.hh = cp.Parameter(n_hard, name="hh")
        self.u_ref = cp.Parameter(nu, name="u_ref") if reference else None
        #: the hard rows go in scaled to unit normals (FirstStepRows.unit_hard_rows) except in the
        #: paper's formulation (u_ref = 0, no rates), whose closed loops stay those recorded
        self.unit_rows = reference or rates is not None
        cost = cp.sum_squares(self.u if self.u_ref is None else self.u - self.u_ref)
        cons = [self.Gh @ self.u <= self.hh]
        self.s: cp.Parameter | None = None
        self.lo: cp.Parameter | None = None
        self.bounded = np.zeros(nu, bool) if rates is None else rates.bounded
        if rates is not None and rates.has_cost:
            self.s, self.r = cp.Parameter(nu, name="s"), cp.Parameter(nu, name="r")
            cost = cost + cp.sum_squares(cp.multiply(self.s, self.u) - self.r)
        if rates is not None and rates.has_bounds:
            idx = np.nonzero(self.bounded)[0]
            self.lo, self.hi = cp.Parameter(idx.size, name="lo"), cp.Parameter(idx.size, name="hi")
            cons += [self.u[idx] >= self.lo, self.u[idx] <= self.hi]
        self.delta = None
        if n_soft:
            self.delta = cp.Variable(n_soft, name="delta")
            self.Gs = cp.Parameter((n_soft, nu), name="Gs")
            self.hs = cp.Parameter(n_soft, name="hs")
            cons.append(self.Gs @ self.u - self.delta <= self.hs)
            cost = cost + cp.sum_squares(cp.multiply(np.sqrt(slack_weights), self.delta))
        cons += input_box(self.u, u_min, u_max).values()
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), cons)
        self._backends: dict[tuple, QPBackend] = {}    # one per solver (path, name, settings)
        self.u_min, self.u_max = np.asarray(u_min, float), np.asarray(u_max, float)
        self.slack_weights = np.asarray(slack_weights, float)
        n, rows = nu + n_soft, n_hard + n_soft
        C = np.zeros((rows, n))
        C[n_hard:, nu:] = -np.eye(n_soft)
        variables = {self.u.id: slice(0, nu)}
        if self.delta is not None:
            variables[self.delta.id] = slice(nu, n)
        #: the same problem for the dense path (module docstring), filled at each solve
        self.dense = DenseQP(H=np.zeros((n, n)), q=np.zeros(n), C=C, lower=np.full(nu + rows, -np.inf),
                             upper=np.full(nu + rows, np.inf), nb=nu, variables=variables)

    def _values(self, Gh: np.ndarray, hh: np.ndarray, rows: FirstStepRows, u_ref: np.ndarray | None,
                rates: StepRates | None) -> list[tuple[cp.Parameter, Any]]:
        """The CVXPY form's Parameter values at this step."""
        values = [(self.Gh, Gh), (self.hh, hh)]
        if self.delta is not None:
            values += [(self.Gs, rows.Gs), (self.hs, rows.hs)]
        if self.u_ref is not None:
            values.append((self.u_ref, np.zeros(self.u.size) if u_ref is None else u_ref))
        if self.s is not None and rates is not None:
            s = rates.first_weight()
            values += [(self.s, s), (self.r, s * (0.0 if rates.u_prev is None else rates.u_prev))]
        if self.lo is not None and rates is not None:
            lo, hi = rates.first_box_finite()
            values += [(self.lo, lo[self.bounded]), (self.hi, hi[self.bounded])]
        return values

    def _fill_dense(self, Gh: np.ndarray, hh: np.ndarray, rows: FirstStepRows, u_ref: np.ndarray | None,
                    rates: StepRates | None) -> None:
        """The dense form's data at this step (module docstring); the same QP as the CVXPY form's."""
        d, nu, n_hard = self.dense, self.u.size, Gh.shape[0]
        s = np.zeros(nu)
        r = np.zeros(nu)
        if self.s is not None and rates is not None:
            s = rates.first_weight()
            r = s * (0.0 if rates.u_prev is None else rates.u_prev)
        d.H.fill(0.0)
        d.H[np.diag_indices(d.q.size)] = 2.0 * np.concatenate([1.0 + s * s, self.slack_weights])
        d.q.fill(0.0)
        d.q[:nu] = -2.0 * ((0.0 if self.u_ref is None or u_ref is None else u_ref) + s * r)
        lo, hi = self.u_min, self.u_max
        if self.lo is not None and rates is not None:
            box_lo, box_hi = rates.first_box_finite()
            lo = np.where(self.bounded, np.maximum(lo, box_lo), lo)
            hi = np.where(self.bounded, np.minimum(hi, box_hi), hi)
        d.lower[:nu], d.upper[:nu] = lo, hi
        d.C[:n_hard, :nu] = Gh
        d.upper[nu:nu + n_hard] = hh
        if self.delta is not None:
            d.C[n_hard:, :nu] = rows.Gs
            d.upper[nu + n_hard:] = rows.hs

    def solve(self, rows: FirstStepRows, solver: QPSolver, u_ref: np.ndarray | None = None,
              rates: StepRates | None = None) -> tuple[SolveOutcome, np.ndarray | None]:
        """Solve with the rows, the reference input and the rates of this step.

        Returns:
            ``(outcome, u)``; u is None when the solve failed.
        """
        Gh, hh = rows.unit_hard_rows() if self.unit_rows else (rows.Gh, rows.hh)
        t0 = time.perf_counter()
        try:
            backend = self._backends.get(solver.key)
            if solver.dense:
                self._fill_dense(Gh, hh, rows, u_ref, rates)
                if backend is None:
                    backend = self._backends[solver.key] = solver.make_backend(self.dense, [self.u])
            else:
                values = self._values(Gh, hh, rows, u_ref, rates)
                if backend is None:
                    for param, value in values:      # CVXPY compiles its map from valued Parameters
                        param.value = value
                    backend = self._backends[solver.key] = solver.make_backend(self.cvxpy_problem, [self.u])
                for param, value in values:
                    backend.set(param, value)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:             # rows that cannot be set (not finite, say): a failed solve
            return failed("bad_data", t0, describe(exc)), None
        out = solver.solve(backend)
        if not out.ok:
            return out, None
        try:
            u = np.asarray(backend.value(self.u), dtype=float).copy()
        except Exception as exc:
            return failed("solver_error", t0, describe(exc)), None
        if u.shape != (self.u.size,) or not np.all(np.isfinite(u)):
            return failed("non_finite", t0, "the QP's solution is not finite"), None
        return out, u


class PointwiseCLFQP(Controller):
    """Hierarchical CLF-QP controller: levels 1..k-1 of (14)-(15), returns u*_{k-1}.

    Args:
        system: the model.
        hierarchy: the tasks and their priorities.
        solver: the QP solver by name: DAQP on the dense path (module docstring), any other through
            CVXPY.
        settings: its settings (default: :data:`lexmpc.qp.settings.DENSE_SETTINGS` on the dense path,
            else :data:`lexmpc.qp.settings.DEFAULT_SETTINGS`).
        barriers: joint limits, hard rows above every task, or None.
        reference: u_ref of the cost |u - u_ref|^2: ``"zero"`` (the paper's (14)-(15)), ``"gravity"``
            (G(q)) or ``"nominal"`` (the nominal law's input).
        rate_weight: w of the rate cost |u - u_prev|_W^2 / dt (a number or one per input; 0: none).
        rate_max: rate bounds [units of u per second], a number or one per input (inf or None: none).
    """

    name = "pointwise"

    def __init__(self, system: System, hierarchy: Hierarchy, solver: str = "DAQP", settings: dict | None = None,
                 barriers: JointLimits | None = None, reference: str = "zero", rate_weight: Any = 0.0,
                 rate_max: Any = None):
        check_binding(system, hierarchy, barriers)
        if not isinstance(reference, str) or reference not in POINTWISE_REFERENCES:
            raise SpecError("reference", f"unknown {reference!r}{did_you_mean(str(reference), POINTWISE_REFERENCES)}; "
                                         "valid references: "
                                         f"{', '.join(POINTWISE_REFERENCES)}")
        self.system, self.hierarchy = system, hierarchy
        self.reference = reference
        #: joint limits as barrier rows above every task, or None
        self.barriers = barriers if barriers is not None and barriers.count else None
        n_bar = self.barriers.count if self.barriers is not None else 0
        path = "dense" if check_solver(solver) == "DAQP" else "cvxpy"
        self.solver = QPSolver(solver, settings, path=path)
        self.nominal = MinNormLaw(system, hierarchy)
        self.u_min, self.u_max = system.input_bounds()
        #: the input rates (cost and bounds), or None
        self.rates = InputRates.build(system.nu, rate_weight, rate_max)
        self._inputs = InputMemory()
        self.levels = [PointwiseLevel(system.nu, n_bar + len(hierarchy.hard_tasks(p)),
                                      np.array([t.slack_weight for t in hierarchy.soft_tasks(p)]),
                                      self.u_min, self.u_max, reference != "zero", self.rates)
                       for p in range(1, hierarchy.solved_levels + 1)]
        self.filter = SafetyFilter(system.nu, n_bar, self.u_min, self.u_max) if n_bar else None
        #: level 1's rows projected within the rate bounds when they conflict (rate bounds only)
        self.rate_filter = None
        if self.rates is not None and self.rates.has_bounds:
            self.rate_filter = SafetyFilter(system.nu, n_bar + len(hierarchy.hard_tasks(1)), self.u_min, self.u_max,
                                            variable_box=True)

    def reset(self) -> None:
        """Forget the previous input (the rate terms start again)."""
        self._inputs.forget()

    def set_previous_input(self, t: float, u: np.ndarray) -> None:
        """Tell the controller the input applied before the next step: the first step's rate terms start from it.

        Args:
            t: the time the input was applied from [s].
            u: the input, shape (nu,).
        """
        self._inputs.remember(check_time(t), finite_vector("u", u, self.system.nu))

    def step(self, t: float, x: np.ndarray, references: References) -> StepResult:
        """Solve levels 1..k-1 of (14)-(15) in order at (t, x) and return u*_{k-1}.

        A failed level p >= 2 keeps u*_{p-1}; a failed level 1 gives the nominal input (51), clipped
        to U (through the safety filter with joint limits). Each is reported and counted.

        Args:
            t: the time [s].
            x: the measured state x(t), shape (nx,).
            references: the set-points of every task.

        Returns:
            The :class:`StepResult`, with one :class:`LevelReport` per solved level.

        Raises:
            SpecError: a state, time or references of the wrong kind or size.
        """
        t0 = time.perf_counter()
        x = self.system.check_state(x)
        t = check_time(t)
        check_references(references)
        check_outputs_once(self.system, self.hierarchy, x)
        rates = None
        if self.rates is not None:
            u_last, dt = self._inputs.previous(t)
            rates = StepRates(self.rates, u_last, dt, dt, self.u_min, self.u_max)
        try:
            result = self._step(t0, t, x, references, rates)
        except SpecError:
            raise
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            box = (self.u_min, self.u_max) if rates is None else rates.first_box()
            result = gravity_fallback(self.system, x, box, time.perf_counter() - t0,
                                      f"the CLF-QP failed ({describe(exc)})")
        if self.rates is not None:
            self._inputs.remember(t, result.u)
        return result

    def reference_input(self, t: float, x: np.ndarray, setpoints: dict) -> np.ndarray | None:
        """The reference input u_ref of the cost |u - u_ref|^2 at (t, x), as ``reference`` chose it.

        Args:
            t: the time [s].
            x: the state, shape (nx,).
            setpoints: {task: (y_d, dy_d, ddy_d)} at t.

        Returns:
            None for ``"zero"`` (the paper's cost u^T u), G(q) for ``"gravity"``, the nominal law's
            input kappa(x) (51) for ``"nominal"``.
        """
        if self.reference == "gravity":
            return np.asarray(self.system.gravity(x[: self.system.n]), dtype=float)
        if self.reference == "nominal":
            return self.nominal.evaluate(t, x, setpoints, clf_rows=False)[0]
        return None

    def _relaxed_first_rows(self, rows: FirstStepRows, u_ref: np.ndarray,
                            rates: StepRates) -> FirstStepRows | None:
        """Level 1's rows relaxed to the least violation within the rate bounds, or None when the
        projection failed. Rows that the rate box meets only at a point (the level's QP failed, the
        projection meets them within MEETS_TOL) are relaxed by that tolerance alone: an exact
        active-set solver (DAQP) calls such a QP infeasible where OSQP's tolerance accepts it.
        """
        if self.rate_filter is None:
            return None
        u = self.rate_filter.project(rows.Gh, rows.hh, u_ref, box=rates.first_box_finite())
        if u is None:
            return None
        hh = np.maximum(rows.hh, rows.Gh @ u) + MEETS_TOL * (1.0 + np.abs(rows.hh))
        return FirstStepRows(rows.Gh, hh, rows.Gs, rows.hs)

    def _step(self, t0: float, t: float, x: np.ndarray, references: References,
              rates: StepRates | None) -> StepResult:
        filters = [f for f in (self.filter, self.rate_filter) if f is not None]
        filter_failures = sum(f.failures for f in filters)
        setpoints = references.at(t)
        ts = TaskSpace(self.system, self.hierarchy, t, x, setpoints)
        u_ref = self.reference_input(t, x, setpoints)
        u_above: np.ndarray | None = None
        fallback, reports = None, []
        for p, level in enumerate(self.levels, start=1):
            rows = first_step_rows(ts, self.hierarchy, p, u_above, self.barriers)
            out, u = level.solve(rows, self.solver, u_ref, rates)
            conflict = False
            if u is None and p == 1 and rates is not None and self.rate_filter is not None:
                # no input meets level 1's rows within the rate bounds: relax them to the least violation
                relaxed = self._relaxed_first_rows(rows, np.zeros(self.system.nu) if u_ref is None else u_ref, rates)
                if relaxed is not None:
                    rows, conflict = relaxed, True
                    retry, u = level.solve(rows, self.solver, u_ref, rates)
                    out = SolveOutcome(retry.ok, retry.status, out.time + retry.time, retry.reason)
            if u is not None and rates is not None and rates.rates.has_bounds:
                u = np.clip(u, *rates.first_box())      # the solver's round-off: the next level's rows
                                                        # are then met by a point inside the rate bounds
            if u is not None:
                u_above = u
                reports.append(LevelReport(p, Status.OK, iterations=1, u0=u, hard_residual=rows.hard_residual(u),
                                           soft_residuals=rows.soft_residuals(u), qp_time=out.time,
                                           qp_failures=int(conflict), rate_conflict=conflict))
                continue
            reports.append(LevelReport(p, Status.SOLVER_FAILED, solver_status=out.status, solver_reason=out.reason,
                                       qp_failures=1 + int(conflict), qp_time=out.time, rate_conflict=conflict))
            cause = f"failed ({out.status})"
            if u_above is None:
                u_above = self.nominal.evaluate(t, x, setpoints)[0]
                filtered = False
                if self.filter is not None and self.barriers is not None:
                    # the limits come first: a level-1 conflict with them (or any failure) gives the
                    # nominal input made safe, the input nearest to it that meets the barrier rows
                    u_above, outcome = self.filter.apply(*self.barriers.rows(ts), u_above)
                    filtered = outcome is not FilterOutcome.FAILED
                fallback = Fallback(FallbackKind.NOMINAL_INPUT, p, cause, filtered)
            else:
                fallback = Fallback(FallbackKind.PREVIOUS_LEVEL, p, cause)
            break
        if u_above is None:         # no level at all, which a Hierarchy does not allow
            raise RuntimeError("PointwiseCLFQP.step: the hierarchy has no level")
        lo, hi = (self.u_min, self.u_max) if rates is None else rates.first_box()
        u, excess = clip_to_bounds(u_above, lo, hi)
        filter_failures = sum(f.failures for f in filters) - filter_failures
        return StepResult(u=u, status=tuple(r.status for r in reports), fallback=fallback,
                          failures=sum(not r.status.usable for r in reports), solve_time=time.perf_counter() - t0,
                          levels=tuple(reports), solver_failures=sum(r.qp_failures for r in reports) + filter_failures,
                          bound_excess=excess)
