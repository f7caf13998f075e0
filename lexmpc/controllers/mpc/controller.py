"""Algorithm 1: hierarchical model predictive task-priority control with CLFs (the paper's method).

At time t with state x(t):
  1. roll the nominal law kappa out over [t, t+T] with the model's own discretization: X*_0, U*_0,
     and V*_{l,0} = V_l(x*_0(t+T)) for every task l;
  2. solve level 1, (17): hard CLF rows of level-1 tasks, slacked CLF rows of level-2 tasks at the
     first step, V_l(x(t+T)) <= V*_{l,0} for every task; warm start U*_0 (feasible by construction);
  3. for p = 2..k-1 solve (18): priority rows (16) of every task in levels 1..p against u*_{p-1}(t),
     slacked rows of level p+1, V_l(x(t+T)) <= V*_{l,p-1}; warm start U*_{p-1} (feasible);
  4. apply u*_{k-1}(t).

Each level lives in one :class:`lexmpc.controllers.mpc.level.MPCLevel` (its QP, NLP, rows, slack
cost and warm starts); this module is the loop over them. Fallbacks (reported in the StepResult and
counted): a failed level p >= 2 keeps u*_{p-1}; a failed level 1 uses the nominal input kappa(x(t)).
A level whose final iterate violates a terminal bound falls back to its warm start, or to the point
nearest the SQP's result on the segment between them that meets them. When the time budget
(``deadline``) runs out, the levels not started are skipped and the last level's input is applied.

Joint limits (``barriers``; docs/mpc.md, section 6): their first-step barrier rows come first among
the hard rows of every level, and along the horizon S x_k <= b (k = 1..N) enter every level as hard
rows. The nominal rollout passes each nominal input through the safety filter (one compiled call up
to the first stage it changes, :meth:`LexMPC._filtered_nominal`), and level 1's warm
start u_0 is projected onto its hard rows (barrier and CLF rows, input bounds); when no input meets
them all, level 1 conflicts with the limits: the step reports it (status BARRIER_CONFLICT, counted as
a failure) and applies the filtered nominal input.

The real-time iteration (mode ``rti``, docs/realtime.md): after the input of a step is known, each
level linearizes its NLP around its solution shifted by one interval and rolled out from the predicted
next state, and condenses its QP (the preparation); when the next state arrives, the levels only put
it, their first-step rows and their terminal bounds into the prepared QP and solve it once (the
feedback), then roll the result out and restore the terminal bounds as every mode does. A step
without a preparation for its time (the first, after a fallback, a control period other than h) runs
the realtime mode's SQP, and so does every step when the level QPs are not on the dense path (a
solver other than DAQP or PROXQP, or N nu above the condensed QP's limit; a warning says so).
``StepResult.latency`` is the feedback's time, ``preparation_time`` the rest.

Input rates (``rate_weight``, ``rate_max``; lexmpc/controllers/rates.py, docs/mpc.md, section 7): the
rate cost enters every level's cost, and the rate bounds are hard in every level and limit the
nominal rollout. Where level 1's CLF rows cannot be met within the rate bounds, they are relaxed to
the least violation (``LevelReport.rate_conflict``, counted in ``summary.json``). The applied input
always meets the rate bounds from the previous step's input (a fallback's input is clipped to them).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ...exceptions import SpecError, describe, did_you_mean
from ...limits.joint_limits import JointLimits
from ...limits.safety_filter import SafetyFilter
from ...model.discretization import rk4_zoh
from ...model.system import System
from ...qp import resolve, uses_condensed
from ...tasks.binding import check_outputs_once
from ...tasks.hierarchy import Hierarchy
from ...tasks.references import References
from ...tasks.taskspace import TaskSpace
from ...validation import finite_vector, positive, whole_number
from ..base import (
    Controller,
    LevelReport,
    Status,
    StepResult,
    check_binding,
    check_references,
    check_time,
    clip_to_bounds,
    gravity_fallback,
)
from ..nominal import MinNormLaw
from ..rates import InputMemory, InputRates, StepRates
from ..rows import ClfRowsAt
from .compiled_horizon import build_compiled_horizon
from .horizon import Grid, Law, nominal_rollout
from .level import MPCLevel, Plan
from .modes import MODES, SQPSettings
from .native_sqp import NativeLevelSQP, native_reason

log = logging.getLogger("lexmpc")


class LexMPC(Controller):
    """The lexicographic CLF-MPC of Algorithm 1.

    Args:
        system: the model (also the MPC's prediction model).
        hierarchy: the tasks and their priorities.
        horizon: the prediction horizon T [s].
        intervals: N, intervals of the horizon (h = T / N).
        input_weight: phi of the cost (62), the weight of |u|^2.
        solver: the QP solver by name (default: the mode's).
        sqp_iterations: the SQP's iteration cap per level (default: the mode's).
        sqp_tol: the SQP's step tolerance (default: the mode's).
        model_substeps: RK4 steps per interval of the model and of the nominal rollout.
        mode: ``"default"``, ``"realtime"``, ``"converged"``, ``"reference"``, ``"codegen"`` or
            ``"rti"`` (the real-time iteration: preparation and feedback; docs/realtime.md). The codegen
            mode runs each level's SQP compiled whole (lexmpc/controllers/mpc/native_sqp.py) where it
            can (:attr:`level_sqp`; ``solver="DAQP"`` requires it), and CVXPYgen-generated OSQP solvers
            on the sparse QP otherwise or with ``solver="OSQP"``.
        settings: the QP solver's settings, overriding the mode's.
        shift_warm_start: also try the previous step's solution shifted by one interval.
        direct: force the direct OSQP path on or off (default: the mode's).
        condensed: solve each level's QP with the dynamics eliminated
            (lexmpc/controllers/mpc/condensed_qp.py: inputs and slacks only) instead of the sparse QP
            over states and inputs; None: the mode's default (the realtime mode's: condensed, DAQP on
            the dense path, unless the direct path or a solver without a dense path is asked for).
            The direct and CVXPYgen paths take the sparse QP only (refused with ``condensed=True``).
        deadline: a per-step time budget [s]; when it runs out the best feasible input so far is used.
        barriers: joint limits, hard at the first step of every level and along the horizon (in the
            ``codegen`` mode only where its compiled level SQP runs: its CVXPYgen solvers have no
            barrier rows).
        rate_weight: w of the rate cost |u_0 - u_prev|_W^2 / dt + sum_k |u_{k+1} - u_k|_W^2 / h in
            every level (a number or one per input; 0: the paper's formulation).
        rate_max: rate bounds [units of u per second], a number or one per input (inf or None: none),
            hard in every level (lexmpc/controllers/rates.py).
        compiled: the model numerics (rollouts, nominal rollout, stage Jacobians, task terms) as
            compiled CasADi functions (lexmpc/controllers/mpc/compiled_horizon.py): None uses them
            when the system's and the outputs' equations run on CasADi symbols and keeps numpy
            otherwise, with a logged notice; True requires them; False keeps numpy.
            :attr:`numerics` says which runs.
        compiled_sqp: each level's SQP loop compiled whole with DAQP's C library
            (lexmpc/controllers/mpc/native_sqp.py; the same maths as the Python loop of
            lexmpc/controllers/mpc/sqp.py on the condensed QP with DAQP): None uses it in the realtime and
            codegen modes where it can run (:attr:`level_sqp` says which runs, and
            :attr:`level_sqp_reason` why not) and keeps the Python loop otherwise; True requires it (any
            mode whose level QPs are condensed and solved by DAQP); False keeps the Python loop.
        qp_factorization: how the compiled level SQP solves its QPs: "riccati" (the default) factors
            the Hessian along the horizon by a Riccati recursion, O(N) and H never formed
            (level_sqp.c, ``structured_qp``), "dense" condenses it and factors the dense
            (N nu) x (N nu) Hessian, O((N nu)^3); the same QP, equal to rounding.
        sqp_backtracks: step lengths the SQP's line search tries, 1, 1/2, ..., 1/2^(k-1) (default: the
            mode's, 8 in every mode).
        sqp_rescue: where a level's SQP result would be replaced by its warm start (it breaks a
            terminal bound all along the segment from the warm start, so the restoration keeps none
            of it), go on from that result for up to this many more SQP iterations before the
            restoration, which stays anchored at the warm start (0 or None: none, the default). For
            the fixed-iteration modes (realtime, codegen): docs/realtime.md, "Over 64 scenarios".
    """

    name = "mpc"

    def __init__(self, system: System, hierarchy: Hierarchy, horizon: float = 0.5, intervals: int = 25,
                 input_weight: float = 0.1, solver: str | None = None, sqp_iterations: int | None = None,
                 sqp_tol: float | None = None, model_substeps: int = 1, mode: str = "default",
                 settings: dict | None = None, shift_warm_start: bool = True, direct: bool | None = None,
                 deadline: float | None = None, barriers: JointLimits | None = None, rate_weight: Any = 0.0,
                 rate_max: Any = None, compiled: bool | None = None, condensed: bool | None = None,
                 compiled_sqp: bool | None = None, qp_factorization: str = "riccati",
                 sqp_backtracks: int | None = None, sqp_rescue: int | None = None):
        check_binding(system, hierarchy, barriers)
        if not isinstance(mode, str) or mode not in MODES:
            raise SpecError("mode", f"unknown {mode!r}{did_you_mean(mode, MODES)}; valid modes: {', '.join(MODES)}")
        #: joint limits, or None
        self.barriers = barriers if barriers is not None and barriers.count else None
        self.system, self.hierarchy = system, hierarchy
        self.N = whole_number("intervals", intervals)
        self.substeps = whole_number("model_substeps", model_substeps)
        self.T = positive("horizon", horizon)
        self.h = self.T / self.N
        self.phi = positive("input_weight", input_weight)
        self.mode = mode
        inputs = self.N * system.nu
        # in the codegen mode DAQP names its compiled SQP (lexmpc/controllers/mpc/native_sqp.py), whose QPs
        # are DAQP's; the mode's own solver resolution (CVXPYgen's OSQP) is what it falls back on
        daqp_named = mode == "codegen" and isinstance(solver, str) and solver.upper() == "DAQP"
        self.solver = resolve(mode, None if daqp_named else solver, settings, direct, condensed, inputs)
        #: the levels solve the condensed QP (else the sparse one)
        self.condensed = uses_condensed(mode, solver, direct, condensed, inputs)
        base = MODES[mode]
        max_iter = base.max_iter if sqp_iterations is None else whole_number("sqp_iterations", sqp_iterations)
        backtracks = base.max_backtracks if sqp_backtracks is None else whole_number("sqp_backtracks", sqp_backtracks)
        self.sqp = SQPSettings(max_iter=max_iter, tol=base.tol if sqp_tol is None else positive("sqp_tol", sqp_tol),
                               max_backtracks=backtracks)
        #: SQP iterations a level goes on for where its result would be replaced by the warm start (0: none)
        self.sqp_rescue = 0 if sqp_rescue is None else whole_number("sqp_rescue", sqp_rescue, minimum=0)
        self.deadline = None if deadline is None else positive("deadline", deadline)
        self.shift_warm_start = shift_warm_start
        self.nominal = MinNormLaw(system, hierarchy)
        self.u_min, self.u_max = system.input_bounds()
        #: the input rates (cost and bounds), or None
        self.rates = InputRates.build(system.nu, rate_weight, rate_max)
        self._inputs = InputMemory()
        #: the applied plan of the last step (the rti mode predicts the next state from it)
        self._plan: Plan | None = None
        #: (t, references, grid) the preparation built for the next step
        self._next_grid: tuple[float, References, Grid] | None = None
        #: (t + h, the rates the preparation assumed for that step), in the rti mode
        self._next_rates: tuple[float, StepRates | None] | None = None
        bounded = self.rates is not None and self.rates.has_bounds
        #: the law rolled out for the warm starts: kappa, through the safety filter with joint limits
        self.warm_law = self.nominal if self.barriers is None else MinNormLaw(system, hierarchy, barriers=self.barriers)
        first_filter = None
        if self.barriers is not None or bounded:
            # level 1's warm-start input projected onto all its hard rows (barrier and CLF rows, U and
            # the rate bounds) by the least-violation projection: a conflict is a result that still
            # breaks a row
            n_bar = self.barriers.count if self.barriers is not None else 0
            first_filter = SafetyFilter(system.nu, n_bar + len(hierarchy.hard_tasks(1)), self.u_min, self.u_max,
                                        variable_box=bounded)
        self.compiled, why = None, "switched off (compiled=False)"
        if compiled is not False:
            self.compiled, why = build_compiled_horizon(system, hierarchy, self.N, self.h, self.substeps,
                                                        filtered=self.barriers is not None)
            if self.compiled is None:
                if compiled:
                    raise SpecError("compiled", f"the compiled model numerics are unavailable: {why}")
                log.info("lexmpc: the MPC's model numerics run in numpy: %s", why)
        #: "c" (generated C), "vm" (CasADi's virtual machine) or "numpy"
        self.numerics = "numpy" if self.compiled is None else self.compiled.backend
        #: why the numerics are not generated C ("" when they are)
        self.numerics_reason = why if self.compiled is None else self.compiled.reason
        #: where the nominal rollout's law runs: "c", "vm" or "numpy" (the compiled stack takes some
        #: level structures only, lexmpc/controllers/symbolic_law.py), and why numpy ("" otherwise)
        nominal_compiled = self.compiled is not None and self.compiled.has_law
        self.nominal_numerics = self.numerics if nominal_compiled else "numpy"
        self.nominal_reason = "" if nominal_compiled else \
            (why if self.compiled is None else self.compiled.nominal_reason)
        if self.compiled is not None and not nominal_compiled:
            log.info("lexmpc: the MPC's nominal rollout runs in numpy: %s", self.nominal_reason)
        #: the law of the nominal rollout and of the warm starts' tails (kappa, filtered with joint limits)
        self.rollout_law: Law = self.warm_law.kappa
        if self.compiled is not None and self.compiled.has_law:
            self.rollout_law = self.compiled.kappa if self.barriers is None else self._filtered_kappa
        tail_law = self.rollout_law
        if mode == "rti" and self.solver.path != "dense":
            log.warning("lexmpc: the rti mode prepares its level QPs on the dense path (the condensed QP with "
                        "DAQP or PROXQP); with %s on the %s path every step runs the realtime mode's SQP",
                        self.solver.name, self.solver.path)
        self.levels = [MPCLevel(p, system, hierarchy, self.N, self.h, self.phi, self.substeps, tail_law,
                                self.barriers, shift_warm_start, warm_filter=first_filter if p == 1 else None,
                                rates=self.rates, compiled=self.compiled, condensed=self.condensed)
                       for p in range(1, hierarchy.solved_levels + 1)]
        for level in self.levels:
            level.rescue = self.sqp_rescue
        #: where each level's SQP loop runs: "c" (compiled whole with the model numerics and DAQP,
        #: lexmpc/controllers/mpc/native_sqp.py) or "python"; and why not "c" ("" when it is, or when it
        #: was not asked for)
        self.level_sqp, self.level_sqp_reason = "python", ""
        if qp_factorization not in ("riccati", "dense"):
            raise SpecError("qp_factorization", f"unknown {qp_factorization!r}; valid: riccati, dense")
        self.qp_factorization = qp_factorization
        if compiled_sqp is not None and not isinstance(compiled_sqp, bool):
            raise SpecError("compiled_sqp", f"must be true or false (or None: the mode's default), "
                                            f"got {compiled_sqp!r}")
        if compiled_sqp is None:
            wanted = (mode == "codegen" and (solver is None or daqp_named) and settings is None) or mode == "realtime"
        else:
            wanted = compiled_sqp
        if wanted:
            why = self._sqp_path_reason(mode, solver, settings) or self._compile_levels(inputs)
            self.level_sqp_reason = why
            if why and compiled_sqp:
                raise SpecError("compiled_sqp", f"the compiled level SQP is unavailable here ({why}); leave "
                                                f"compiled_sqp unset to run the SQP in Python where it cannot run")
            if why and daqp_named:
                raise SpecError("solver", f"DAQP in the codegen mode is its compiled SQP, unavailable here ({why}); "
                                          f"name OSQP for CVXPYgen's solvers, or use mode 'realtime' (DAQP on the "
                                          f"Python SQP where the compiled one cannot run)")
            if why and mode == "codegen" and self.barriers is None:
                log.warning("lexmpc: the codegen mode's compiled SQP is unavailable (%s); its levels run the "
                            "SQP in Python on CVXPYgen-generated OSQP solvers", why)
            elif why and mode != "codegen":
                log.info("lexmpc: the MPC's level SQP runs in Python: %s", why)
        if self.barriers is not None and mode == "codegen" and self.level_sqp != "c":
            why = self.level_sqp_reason or "not asked for (compiled_sqp=False, or a solver or QP settings named)"
            raise SpecError("barriers", f"the codegen mode takes joint limits in its compiled level SQP only, "
                                        f"which does not run here ({why}); its CVXPYgen solvers have no barrier "
                                        f"rows: use mode 'realtime'")
        if self.solver.codegen and self.level_sqp != "c":
            from ...qp.codegen import require_cvxpygen
            require_cvxpygen()               # refused here, not at the first step

    def _sqp_path_reason(self, mode: str, solver: str | None, settings: dict | None) -> str:
        """Why the levels' QPs are not those the compiled SQP solves (condensed, DAQP with its default
        settings, one SQP per level) in this configuration ("" when they are).
        """
        if mode in ("rti", "reference"):
            return f"the {mode} mode has its own loop" if mode == "rti" else "the reference mode solves the sparse QP"
        if settings is not None:
            return "QP settings were given (the compiled SQP runs DAQP with its own)"
        if mode == "codegen":
            return "" if solver is None or solver.upper() == "DAQP" else f"the QP solver {solver} was named"
        if self.solver.name != "DAQP" or self.solver.path != "dense":
            return f"the level QPs are solved by {self.solver.name} on the {self.solver.path} path, not DAQP"
        if not self.condensed:
            return "the level QPs are sparse"
        return ""

    def _compile_levels(self, inputs: int) -> str:
        """Give every level its SQP compiled whole (:class:`NativeLevelSQP`); why not ("" when done)."""
        why = native_reason(self.compiled, inputs)
        if why or self.compiled is None:
            return why
        if self.barriers is not None and not self.compiled.has_model_terms:
            return f"the joint limits' barrier rows need the compiled law and M^-1 ({self.nominal_reason})"
        try:
            compiled = self.compiled

            def native(sqp: SQPSettings, level: MPCLevel) -> NativeLevelSQP:
                return NativeLevelSQP(compiled, sqp, level.cost_tasks, level.tasks, level.n_hard_rows,
                                      level.slack_weights, self.phi, self.h, self.rates,
                                      structured=self.qp_factorization == "riccati", limits=level.limits,
                                      n_barrier=0 if self.barriers is None else self.barriers.count)
            natives = [native(self.sqp, level) for level in self.levels]
            rescue = SQPSettings(self.sqp_rescue, self.sqp.tol, self.sqp.max_backtracks)
            rescues = [native(rescue, level) if self.sqp_rescue else None for level in self.levels]
        except Exception as exc:             # a compiler or linker that fails: the Python SQP stays
            return f"building it failed ({type(exc).__name__}: {str(exc)[:200]})"
        for level, compiled_sqp, rescue_sqp in zip(self.levels, natives, rescues):
            level.native, level.rescue_native = compiled_sqp, rescue_sqp
        self.level_sqp = "c"
        return ""

    def nominal_plan(self, x: np.ndarray, grid: Grid, references: References, rates: StepRates | None) -> Plan:
        """The nominal law's closed loop over the horizon from x (Algorithm 1, first line), kappa
        filtered by the safety filter with joint limits and clipped into U (and the rate bounds).
        """
        bounded = rates is not None and rates.rates.has_bounds
        if self.barriers is not None and self.compiled is not None and self.compiled.has_filtered_nominal \
                and not bounded:
            X, U = self._filtered_nominal(x, grid, references)
        else:
            X, U = nominal_rollout(self.system, self.rollout_law, x, grid, references, self.substeps, rates,
                                   compiled=self.compiled)
        return Plan(U, X)

    def _filtered_nominal(self, x: np.ndarray, grid: Grid, references: References) -> tuple[np.ndarray, np.ndarray]:
        """(X, U) of the filtered nominal rollout with joint limits: one compiled call up to the first
        stage where the safety filter would change kappa (or the compiled law flags a near-singular
        state), then :meth:`_filtered_kappa` stage by stage from there. The same inputs as the loop of
        :func:`nominal_rollout` over :meth:`_filtered_kappa` (where no row is within rounding of its
        tolerance: the check runs on all stages at once).
        """
        assert self.compiled is not None and self.barriers is not None
        n, N = self.system.n, self.N
        X, U_law, near, Minv, drift = self.compiled.nominal_terms(x, grid, self.u_min, self.u_max)
        with np.errstate(over="ignore", invalid="ignore"):
            G, h = self.barriers.rows_at(X[:-1, :n], X[:-1, n:], Minv, drift)
            kept = ~near & SafetyFilter.meets_each(G, h, U_law)
        first = N if kept.all() else int(np.argmin(kept))
        U = np.empty((N, self.system.nu))
        U[:first] = np.clip(U_law[:first], self.u_min, self.u_max)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for k in range(first, N):       # from the first stage the filter changes: as the Python loop
                U[k] = self._filtered_kappa(grid.t[k], X[k], references.at(grid.t[k]))
                X[k + 1] = self.compiled.step(X[k], U[k])
        return X, U

    def _filtered_kappa(self, t: float, x: np.ndarray, setpoints: dict) -> np.ndarray:
        """:meth:`MinNormLaw.kappa` with joint limits from the compiled law and model terms: kappa(x),
        then the safety filter on the barrier rows at x, then the input bounds (numpy's law where the
        compiled one flags a near-singular state).
        """
        assert self.compiled is not None and self.barriers is not None and self.warm_law.filter is not None
        u, near, Minv, drift = self.compiled.law_terms(x, setpoints)
        if near:
            self.compiled.numpy_law_evaluations += 1
            return self.warm_law.kappa(t, x, setpoints)
        n = self.system.n
        G, h = self.barriers.rows_at(x[:n], x[n:], Minv, drift)
        return clip_to_bounds(self.warm_law.filter.apply(G, h, u)[0], self.u_min, self.u_max)[0]

    def info(self) -> dict:
        """What the MPC computes with, as ``summary.json`` records it (its ``controller_info``).

        Returns:
            The model numerics ("c", "vm" or "numpy", and why not C), the nominal-law evaluations left
            to numpy at near-singular states, the QP solver and path, and the SQP settings the mode gave.
        """
        native = self.level_sqp == "c"
        return {"numerics": self.numerics, "numerics_reason": self.numerics_reason,
                "numpy_law_evaluations": 0 if self.compiled is None else self.compiled.numpy_law_evaluations,
                "nominal_numerics": self.nominal_numerics, "nominal_reason": self.nominal_reason,
                "qp_solver": "DAQP" if native else self.solver.name,
                "qp_path": "compiled" if native else self.solver.path,
                "qp_fallbacks": [] if native else list(self.solver.fallbacks),
                "condensed": native or bool(self.condensed),
                "level_sqp": self.level_sqp, "level_sqp_reason": self.level_sqp_reason,
                "qp_factorization": self.qp_factorization if native else "",
                "sqp_iterations": int(self.sqp.max_iter), "sqp_tol": float(self.sqp.tol),
                "sqp_backtracks": int(self.sqp.max_backtracks), "sqp_rescue": int(self.sqp_rescue),
                "rescues": sum(level.rescues for level in self.levels)}

    def reset(self) -> None:
        """Forget the shifted warm starts, multipliers and previous input of earlier steps."""
        for level in self.levels:
            level.forget()
        self._inputs.forget()
        self._next_rates = None

    def set_previous_input(self, t: float, u: np.ndarray) -> None:
        """Tell the MPC the input applied before the next step (the actuators' present command when a
        loop starts, say): the first step's rate terms start from it instead of from nothing.

        Args:
            t: the time the input was applied from [s].
            u: the input, shape (nu,).
        """
        self._inputs.remember(check_time(t), finite_vector("u", u, self.system.nu))

    def step(self, t: float, x: np.ndarray, references: References) -> StepResult:
        """One step of Algorithm 1; never raises on a numerical failure.

        The nominal law (51) is rolled out over [t, t+T] with the model's own discretization, giving
        the terminal values V*_{l,0}; level 1 solves (17) and levels p = 2..k-1 solve (18), each from a
        feasible warm start; u*_{k-1}(t) is applied. A failed level p >= 2 keeps u*_{p-1}, a failed
        level 1 the nominal input; a failure outside the level QPs (a singular mass matrix in the
        nominal rollout, say) gives the documented last fallback, gravity compensation.

        Args:
            t: the time [s].
            x: the measured state x(t), shape (nx,).
            references: the set-points of every task (looked up along the horizon).

        Returns:
            The :class:`StepResult`, with one :class:`LevelReport` per solved level.

        Raises:
            SpecError: bad input (a state or time that is not finite, references that are not).
        """
        start = time.perf_counter()
        x = self.system.check_state(x)
        t = check_time(t)
        check_references(references)
        check_outputs_once(self.system, self.hierarchy, x)
        rates = self._prepared_rates(t, self.step_rates(t))
        try:
            result = self._step(start, t, x, references, rates)
        except SpecError:
            raise
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            self.reset()
            box = (self.u_min, self.u_max) if rates is None else rates.first_box()
            result = gravity_fallback(self.system, x, box, time.perf_counter() - start,
                                      f"the MPC failed ({describe(exc)})")
        if self.rates is not None:
            self._inputs.remember(t, result.u)
        if self.rti:
            ready = time.perf_counter()
            self._prepare(t, x, result.u, references)
            result.preparation_time = time.perf_counter() - ready
            result.solve_time += result.preparation_time
        return result

    @property
    def rti(self) -> bool:
        """The real-time iteration (mode ``rti``): each step prepares the next (module docstring)."""
        return self.mode == "rti"

    def _grid(self, t: float, references: References) -> Grid:
        """The horizon's grid at t: the one the preparation built for t with the same references, or a new one."""
        ready, self._next_grid = self._next_grid, None
        if ready is not None and ready[0] == t and ready[1] is references:
            return ready[2]
        return Grid.build(t, self.h, self.N, references, self.hierarchy.names)

    def _prepare(self, t: float, x: np.ndarray, u: np.ndarray, references: References) -> None:
        """The preparation of the step at t + h for every level, from the state the model predicts
        under u (the applied plan's x_1 when u is its u_0). Never raises: a level that cannot be
        prepared runs the regular SQP at the next step.
        """
        plan, self._plan = self._plan, None
        if self.solver.path != "dense":
            return
        try:
            if plan is not None and np.array_equal(u, plan.U[0]):
                x_next = plan.X[1]
            else:
                x_next = rk4_zoh(self.system, x, u, self.h, self.substeps)
            if not np.all(np.isfinite(x_next)):
                return
            t_next = t + self.h
            grid = Grid.build(t_next, self.h, self.N, references, self.hierarchy.names)
            self._next_grid = (t_next, references, grid)
            rates = self.step_rates(t_next)
            self._next_rates = (t_next, rates)
            for level in self.levels:
                level.prepare(grid, x_next, rates, self.solver)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            for level in self.levels:
                level.forget()
            log.debug("lexmpc: the preparation of the step at t = %g failed: %s", t + self.h, describe(exc))

    def _prepared_rates(self, t: float, rates: StepRates | None) -> StepRates | None:
        """The rates the preparation assumed for the step at t, when they are this step's up to the
        rounding of the times (t + h against the caller's t): the prepared Hessian, factorized with
        them, then serves the feedback (lexmpc/qp/dense.py). Otherwise this step's own.
        """
        ready, self._next_rates = self._next_rates, None
        if ready is None or rates is None or ready[1] is None or abs(ready[0] - t) > 1e-9:
            return rates
        pre = ready[1]
        same_input = (pre.u_prev is None and rates.u_prev is None) or (
            pre.u_prev is not None and rates.u_prev is not None and np.array_equal(pre.u_prev, rates.u_prev))
        return pre if same_input and abs(pre.dt - rates.dt) <= 1e-9 * self.h else rates

    def step_rates(self, t: float) -> StepRates | None:
        """The input rates of a step at t: the options with the previous input.

        Args:
            t: the time of the step [s].

        Returns:
            The step's rate terms and bounds, or None without rates.
        """
        if self.rates is None:
            return None
        u_prev, dt = self._inputs.previous(t)
        return StepRates(self.rates, u_prev, dt, self.h, self.u_min, self.u_max)

    def _step(self, start: float, t: float, x: np.ndarray, references: References,
              rates: StepRates | None) -> StepResult:
        filters = self._filter_failures()
        until = None if self.deadline is None else start + self.deadline
        grid = self._grid(t, references)
        # the first-step rows' terms at x(t): on the compiled level SQP's path one compiled call; on the
        # Python loop numpy's task space (its closed loops as they were, bit for bit)
        ts: TaskSpace | ClfRowsAt = self.compiled.clf_rows(x, grid, self.barriers) \
            if self.level_sqp == "c" and self.compiled is not None \
            else TaskSpace(self.system, self.hierarchy, t, x, references.at(t))
        plan = self.nominal_plan(x, grid, references, rates)                # 1. the nominal plan
        reports: list[LevelReport] = []
        fallback, deadline_hit, stopped = None, False, None
        for level in self.levels:                                           # 2.-3. the levels in order
            if until is not None and time.perf_counter() > until:
                reports += [LevelReport(lv.p, Status.SKIPPED) for lv in self.levels[level.p - 1:]]
                deadline_hit, stopped = True, level.p
                break
            solve = level.feedback if self.rti else level.run
            outcome = solve(ts, grid, x, plan, self.solver, self.sqp, t, deadline=until, rates=rates)
            reports.append(outcome.report)
            deadline_hit |= outcome.report.status is Status.DEADLINE
            plan = outcome.plan
            if outcome.fallback is not None:
                fallback, stopped = outcome.fallback, level.p
                break
        if stopped is not None:
            for lv in self.levels[stopped - 1:]:
                lv.forget()                 # levels not solved this step: their memory would be stale
        lo, hi = (self.u_min, self.u_max) if rates is None else rates.first_box()
        u, excess = clip_to_bounds(plan.U[0].copy(), lo, hi)                      # 4. apply u*_{k-1}(t)
        self._plan = plan
        return StepResult(u=u, status=tuple(r.status for r in reports), fallback=fallback,
                          failures=sum(not (r.status.usable or r.status is Status.SKIPPED) for r in reports),
                          solve_time=time.perf_counter() - start, levels=tuple(reports), deadline_hit=deadline_hit,
                          solver_failures=sum(r.qp_failures for r in reports) + self._filter_failures() - filters,
                          bound_excess=excess)

    def _filter_failures(self) -> int:
        """Failed solves of the safety filters so far (the nominal rollout's and level 1's warm start's)."""
        filters = [self.warm_law.filter, self.levels[0].warm_filter if self.levels else None]
        return sum(f.failures for f in filters if f is not None)
