"""The MPC's model numerics along a horizon as compiled functions (lexmpc/model/compiled.py).

One call each, instead of a Python loop over stages:

    nominal   (x_0, r_0..r_{N-1})   -> x_1..x_N, u_0..u_{N-1}     u_k = kappa(x_k, r_k), x_{k+1} = Phi(x_k, u_k)
    rollout   (x_0, u_0..u_{N-1})   -> x_1..x_N                   (CasADi mapaccum of Phi)
    jacobians (x_k, u_k), k < N     -> Phi, A_k = dPhi/dx, B_k = dPhi/du   (CasADi map, AD of the RK4 steps)
    eta_i     (x_k, y_d, dy_d)      -> eta_i, E_i = d eta_i / dx  for each task, mapped over the N stages
    clf_rows  (x(t), r_0)           -> L_g V_i, L_f V_i + sigma_i of every task   (the first-step rows (58))
    shifted   (x_0, u_1..u_{N-1})   -> x_1..x_N with u_N-1 = kappa(x_{N-1})  (the shifted warm start)

Phi is the same ZOH-RK4 (``substeps`` RK4 steps) as :func:`lexmpc.model.rk4_zoh`, kappa the nominal
law of :mod:`lexmpc.controllers.symbolic_law`; large dynamics (the Panda's) are called blocks with
analytic derivatives (:mod:`lexmpc.model.symbolic_blocks`), not one inlined expression. With joint
limits the nominal rollout is compiled up to the safety filter (``nominal_filtered``: the clipped law
rolled out, with M^-1 and the drift at each stage for the barrier rows); the filter itself stays in
numpy. Everything is built from the system's and the
outputs' equations on CasADi symbols; :func:`build_compiled_horizon` returns None with the reason when they do
not (the MPC then keeps the numpy path and logs a notice). The libraries are generated into one
C file per configuration and cached on disk (keyed by the functions' structure and constants).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from ...exceptions import SpecError
from ...model.compiled import FastCall, compile_library
from ...model.discretization import rk4_zoh
from ...model.symbolic import require_casadi, xdot_expr
from ...model.symbolic_blocks import (
    BLOCKS_ABOVE,
    dynamics_blocks,
    inverse_dynamics_terms,
    inverse_mass,
    inverse_mass_and_drift,
    rk4_blocks,
)
from ...model.system import System
from ...tasks.hierarchy import Hierarchy
from ...tasks.task import Task
from ..nominal import MinNormLaw
from ..rows import ClfRowsAt
from ..stack import DAMPING_THRESHOLD
from ..symbolic_law import (
    compilable,
    kappa_blocks,
    kappa_expr,
    model_terms,
    output_terms,
    reference_rows,
    reference_size,
    split_references,
    stack_references,
    structural_zeros,
    symbolic_reason,
)
from .horizon import Grid

if TYPE_CHECKING:
    from ...limits.joint_limits import JointLimits

log = logging.getLogger("lexmpc")


def _rk4_expr(system: System, x: Any, u: Any, h: float, substeps: int) -> Any:
    z = x
    dt = h / substeps
    for _ in range(substeps):
        k1 = xdot_expr(system, z, u)
        k2 = xdot_expr(system, z + 0.5 * dt * k1, u)
        k3 = xdot_expr(system, z + 0.5 * dt * k2, u)
        k4 = xdot_expr(system, z + dt * k3, u)
        z = z + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return z


#: above this many CasADi instructions (in the functions of one horizon, each function counted once
#: however many others call it, as the generated C has it once) compiling inlined dynamics does not
#: pay off: gcc's time grows faster than linearly in a function's length. The Panda's forward dynamics
#: inlined through a symbolic 7 x 7 solve gave 60,615 (171,021 with its nominal law; counted then with
#: a function again at each caller), whose C (10 MB) gcc -O2 had not compiled after 10 minutes and
#: 10 GB; the largest teaching system, the cart-chain, has 7,630 and compiles in a few seconds. Large
#: dynamics are compiled as called blocks instead (BLOCKS_ABOVE, lexmpc/model/symbolic_blocks.py)
MAX_INSTRUCTIONS = 20_000
#: the same bound for dynamics compiled as called blocks, where each block is generated once and
#: called: the Panda's horizon has 67,684 instructions in all and builds in about 24 s
MAX_BLOCK_INSTRUCTIONS = 150_000


class TooLarge(ValueError):
    """The symbolic model would compile into functions too large to pay off."""


def _instructions(f: Any, seen: set | None = None) -> int:
    """CasADi instructions of ``f``, with those of the functions it calls (maps, accumulations), each
    function counted once across the calls that share ``seen`` (the generated C has it once).
    """
    seen = set() if seen is None else seen
    try:
        key = (f.name(), int(f.n_instructions()), int(f.n_in()), int(f.n_out()))
        if key in seen:
            return 0
        seen.add(key)
        total = key[1]
        if f.is_a("MXFunction") or f.is_a("Map") or f.is_a("Mapaccum"):
            total += sum(_instructions(f.get_function(name), seen) for name in f.get_function())
        return total
    except Exception:
        return 0


def _named(name: str, f: Any) -> Any:
    """``f`` under another name (an MX wrapper: the call is not inlined)."""
    ca = require_casadi()
    args = f.mx_in()
    return ca.Function(name, args, f.call(args))


class CompiledHorizon:
    """Compiled rollouts, nominal rollouts, stage Jacobians and task terms of one MPC configuration.

    Args:
        system: the model (its equations run on CasADi symbols).
        hierarchy: the tasks (their outputs too).
        N: intervals of the horizon.
        h: the interval [s].
        substeps: RK4 steps per interval.
        nominal: also compile the nominal law (False: rollouts and derivatives only).
        filtered: the rollout's law passes through a safety filter (joint limits): the law, M^-1 and
            the drift M^-1 (C dq + G), one interval Phi and the rollout of the clipped law with those
            terms (:meth:`nominal_terms`) are compiled, and the caller filters in numpy
            (:meth:`law_terms`), instead of the one compiled nominal rollout.
        compile_c: False keeps CasADi's virtual machine (default: C where a compiler exists).

    Attributes:
        backend: "c" (generated C) or "vm" (CasADi's virtual machine).
        reason: why the virtual machine runs ("" with C).
        has_nominal: the nominal rollout is compiled (one call).
        has_law: the nominal law kappa is compiled (with or without the rollout).
        has_shift: the shifted warm start (previous inputs rolled out, kappa appended) is one call.
        has_filtered_nominal: a ``filtered`` horizon's nominal rollout is one call up to the safety
            filter (:meth:`nominal_terms`).
        nominal_reason: why it is not ("" when it is).
    """

    def __init__(self, system: System, hierarchy: Hierarchy, N: int, h: float, substeps: int,
                 nominal: bool = True, compile_c: bool | None = None,
                 damping_threshold: float = DAMPING_THRESHOLD, filtered: bool = False):
        ca = require_casadi()
        self.system, self.hierarchy, self.N = system, hierarchy, N
        nx, nu = system.nx, system.nu
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        #: the dynamics compile as called blocks (lexmpc/model/symbolic_blocks.py), not inlined
        self.blocks = int(ca.Function("xdot", [x, u], [xdot_expr(system, x, u)]).n_instructions()) > BLOCKS_ABOVE
        if self.blocks:
            step, jac = rk4_blocks(*dynamics_blocks(system), nx, nu, h, substeps)
        else:
            step = ca.Function("phi", [x, u], [_rk4_expr(system, x, u, h, substeps)])
            xn = step(x, u)
            jac = ca.Function("phi_jac", [x, u], [xn, ca.densify(ca.jacobian(xn, x)),
                                                  ca.densify(ca.jacobian(xn, u))])
        fns = [_named("rollout", step.mapaccum(N)), jac.map("jacobians", "serial", N, [], [])]
        self.tasks = list(hierarchy.tasks)
        n = system.n
        m_all = sum(t.dim for t in self.tasks)
        yd, dyd = ca.SX.sym("yd", m_all), ca.SX.sym("dyd", m_all)
        etas: list[Any] = []
        Vs: list[Any] = []
        offset, start = 0, 0
        #: task name -> its rows in the stacked eta of every task
        self.rows: dict[str, slice] = {}
        for t in self.tasks:
            m = t.dim
            y, J, _ = output_terms(system, t, x[:n], x[n:])
            eta = ca.vertcat(y - yd[offset:offset + m], ca.mtimes(J, x[n:]) - dyd[offset:offset + m])
            self.rows[t.name] = slice(start, start + 2 * m)
            start += 2 * m
            etas.append(eta)
            Vs.append(ca.bilin(ca.DM(t.clf.P_eps), eta, eta))
            offset += m
        eta_all = ca.vertcat(*etas)
        fns.append(self._clf_rows_function(x))
        # eta of every task (with its Jacobian) at one state, and mapped over the N stages; V_l of
        # every task at one state (the terminal values)
        f = ca.Function("etas", [x, yd, dyd], [eta_all, ca.densify(ca.jacobian(eta_all, x))])
        fns += [f, f.map("etas_N", "serial", N, [], []),
                ca.Function("eta_values_N", [x, yd, dyd], [eta_all]).map("eta_values_N", "serial", N, [], []),
                ca.Function("terminal", [x, yd, dyd], [ca.vertcat(*Vs)])]
        self.has_nominal = False
        #: the law kappa is compiled (with joint limits: its rollout up to the filter, has_filtered_nominal)
        self.has_law = False
        #: one interval Phi is compiled on its own (:meth:`step`)
        self.has_step = False
        #: the nominal rollout of a ``filtered`` horizon is compiled up to its filter (:meth:`nominal_terms`)
        self.has_filtered_nominal = False
        #: the shifted warm start is compiled (:meth:`shifted`)
        self.has_shift = False
        #: why the nominal law runs in numpy ("" when it is compiled)
        self.nominal_reason = "" if nominal else "switched off (nominal=False)"
        #: evaluations of the nominal law left to numpy at near-singular states (symbolic_law.py)
        self.numpy_law_evaluations = 0
        zeros = structural_zeros(system, hierarchy) if nominal and not symbolic_reason(system, hierarchy) else None
        if nominal and zeros is not None:
            self.nominal_reason = compilable(system, hierarchy, zeros)
        if nominal and zeros is not None and not self.nominal_reason:
            if self.blocks:
                law = kappa_blocks(system, hierarchy, zeros, damping_threshold)
                xs, r = ca.MX.sym("x", nx), ca.MX.sym("r", reference_size(hierarchy))
                uk, flag = law(xs, r)
            else:
                xs, r = x, ca.SX.sym("r", reference_size(hierarchy))
                uk, flag = kappa_expr(system, hierarchy, x, r, zeros, damping_threshold)
                law = ca.Function("kappa", [x, r], [uk, flag])
            fns.append(law)
            if filtered:
                # what the safety filter's barrier rows need (JointLimits.rows_at), one interval, and
                # the rollout of the clipped law with those terms at every stage (nominal_terms)
                terms = inverse_mass_and_drift(system)
                fns += [terms, _named("phi", step), self._filtered_function(step, law, terms, N)]
                self.has_step = True
                self.has_filtered_nominal = True
            else:
                stage = ca.Function("stage", [xs, r], [step(xs, uk), uk, flag])
                fns.append(_named("nominal", stage.mapaccum(N)))
                self.has_nominal = True
                if N >= 2:
                    fns.append(self._shift_function(step, law, N))
                    self.has_shift = True
            self.has_law = True
            self._law = MinNormLaw(system, hierarchy, damping_threshold)
            self._h, self._substeps = h, substeps
        #: the size of the functions (CasADi's instructions of each, its maps and accumulations inside)
        seen: set = set()
        self.instructions = sum(_instructions(f, seen) for f in fns)
        if self.instructions > (MAX_BLOCK_INSTRUCTIONS if self.blocks else MAX_INSTRUCTIONS):
            limit = MAX_BLOCK_INSTRUCTIONS if self.blocks else MAX_INSTRUCTIONS
            raise TooLarge(f"the symbolic model is too large to compile usefully ({self.instructions} "
                           f"instructions, more than {limit}); numpy is faster")
        #: the compiled functions' names and the sizes of their inputs and outputs (dense, in order)
        self.function_sizes = {f.name(): (tuple(int(f.nnz_in(i)) for i in range(f.n_in())),
                                          tuple(int(f.nnz_out(i)) for i in range(f.n_out()))) for f in fns}
        functions, self.backend, self.reason, library = compile_library(fns, f"horizon_{system.name}_{N}", compile_c)
        #: the generated library (None on the virtual machine): the compiled SQP calls its functions from C
        self.library = library
        self._f = {name: FastCall(f) for name, f in functions.items()}
        self._task_ids = {t.name: id(t) for t in self.tasks}
        self._task_index = {t.name: i for i, t in enumerate(self.tasks)}
        self._names = [t.name for t in self.tasks]
        #: task name -> its references (y_d, dy_d, ddy_d) in the stacked r
        self._reference_rows = reference_rows(hierarchy)

    @property
    def has_model_terms(self) -> bool:
        """M^-1 and the drift are compiled (``filtered`` horizons with a compiled law): the joint limits'
        barrier rows at a state (:meth:`law_terms`, :meth:`clf_rows` with ``barriers``).
        """
        return "model_terms" in self._f

    def _clf_rows_function(self, x: Any) -> Any:
        """The SX function ``clf_rows`` (x, r) -> (L_g V, psi0) of every task at one state, r the stacked
        references of :func:`stack_references`: the CLF row terms (58) of lexmpc/tasks/taskspace.py,

            eta = (y - y_d, J dq - dy_d),   b = -J M^-1 (C dq + G) + Jdot dq                (37)
            psi0 = eta^T (F^T P + P F) eta + 2 eta^T P G (b - ddy_d) + c3 eta^T P eta      (58), (46)
            L_g V = 2 eta^T P G J M^-1

        with M^-1 and the drift from the state equation on symbols (an LDL^T of M for dynamics in blocks).
        """
        ca = require_casadi()
        system = self.system
        n = system.n
        if self.blocks:
            _, _, M, bias = inverse_dynamics_terms(system, x)
            Minv, Minv_bias = inverse_mass(M, bias)
            drift = -Minv_bias
        else:
            _, Minv, drift = model_terms(system, x)
        r = ca.SX.sym("r", reference_size(self.hierarchy))
        refs = split_references(self.hierarchy, r)
        LgV, psi0 = [], []
        for t in self.tasks:
            clf = t.clf
            yd, dyd, ddyd = refs[t.name]
            y, J, jdq = output_terms(system, t, x[:n], x[n:])
            eta = ca.vertcat(y - yd, ca.mtimes(J, x[n:]) - dyd)
            pg = ca.mtimes(ca.DM(clf.PG2).T, eta)                          # 2 G^T P eta
            b = ca.mtimes(J, drift) + jdq
            psi0.append(ca.bilin(ca.DM(clf.FtP_PF), eta, eta) + ca.dot(pg, b - ddyd)
                        + clf.c3 * ca.bilin(ca.DM(clf.P_eps), eta, eta))
            LgV.append(ca.mtimes([pg.T, J, Minv]))
        return ca.Function("clf_rows", [x, r], [ca.densify(ca.vertcat(*LgV)), ca.densify(ca.vertcat(*psi0))])

    def _shift_function(self, step: Any, law: Any, N: int) -> Any:
        """The MX function ``shifted`` (x_0, u_1..u_{N-1}, r_{N-1}) -> (x_1..x_N, u_N-1 = kappa(x_{N-1}),
        flag): the previous solution's inputs shifted by one interval, rolled out, and the nominal input
        appended at x_{N-1} (the same Phi as ``rollout``, so the same numbers).
        """
        ca = require_casadi()
        nx, nu = self.system.nx, self.system.nu
        x0, U, r = ca.MX.sym("x0", nx), ca.MX.sym("U", nu, N - 1), ca.MX.sym("r", reference_size(self.hierarchy))
        X = step.mapaccum(N - 1)(x0, U)
        u_tail, flag = law(X[:, -1], r)
        return ca.Function("shifted", [x0, U, r], [ca.horzcat(X, step(X[:, -1], u_tail)), u_tail, flag])

    def _filtered_function(self, step: Any, law: Any, terms: Any, N: int) -> Any:
        """The MX function ``nominal_filtered`` (x_0, r_0..r_{N-1}, lo, hi) -> (x_1..x_N, kappa(x_k),
        flags, M^-1(x_k), drift(x_k)), k < N: the rollout x_{k+1} = Phi(x_k, clip(kappa(x_k), lo, hi)),
        with what the safety filter checks at each stage (lo, hi given once per stage).
        """
        ca = require_casadi()
        nx, nu = self.system.nx, self.system.nu
        xs, r = ca.MX.sym("x", nx), ca.MX.sym("r", reference_size(self.hierarchy))
        lo, hi = ca.MX.sym("lo", nu), ca.MX.sym("hi", nu)
        uk, flag = law(xs, r)
        Minv, drift = terms(xs)
        stage = ca.Function("filtered_stage", [xs, r, lo, hi],
                            [step(xs, ca.fmin(ca.fmax(uk, lo), hi)), uk, flag, Minv, drift])
        return _named("nominal_filtered", stage.mapaccum(N))

    def _call(self, name: str, *args: Any) -> list[np.ndarray]:
        """Flat column-major results of one compiled function (arguments laid out the same way)."""
        return self._f[name](*args)

    # ----- what the MPC calls ---------------------------------------------------------------------
    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """X (..., N+1, nx) of U (..., N, nu) from x0: one compiled call per input sequence."""
        if U.ndim == 3:
            return np.stack([self.rollout(x0, Uk) for Uk in U])
        X = np.empty((U.shape[0] + 1, x0.size))
        X[0] = x0
        X[1:] = self._call("rollout", x0, U)[0].reshape(-1, x0.size)
        return X

    def nominal(self, x0: np.ndarray, times: np.ndarray, setpoints: list[dict] | None,
                grid: Grid | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(X (N+1, nx), U (N, nu)) of the nominal law's closed loop from x0 over the horizon, the
        references from ``setpoints`` (one dict per stage) or, when None, from ``grid``.

        From the first stage the compiled law flags as near-singular on, the rollout continues with
        the numpy law (the same law, with its exact priority there).
        """
        if setpoints is None:
            if grid is None:
                raise ValueError("CompiledHorizon.nominal: give the setpoints or the grid")
            R = self.references(grid)[2][: self.N]
            stages = grid
        else:
            R = np.stack([stack_references(self.hierarchy, sp) for sp in setpoints[: self.N]])
        Xs, Us, flags = self._call("nominal", x0, R)
        nx, nu = self.system.nx, self.system.nu
        X, U = np.vstack([x0[None, :], Xs.reshape(-1, nx)]), Us.reshape(-1, nu)
        flagged = np.nonzero(flags)[0]
        if flagged.size:
            if setpoints is None:
                setpoints = stages.setpoints
            for k in range(int(flagged[0]), self.N):
                U[k] = self._law.kappa(times[k], X[k], setpoints[k])
                X[k + 1] = rk4_zoh(self.system, X[k], U[k], self._h, self._substeps)
                self.numpy_law_evaluations += 1
        return X, U

    def nominal_terms(self, x0: np.ndarray, grid: Grid, u_min: np.ndarray, u_max: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The nominal rollout of a ``filtered`` horizon up to its safety filter, in one call: the
        rollout x_{k+1} = Phi(x_k, clip(kappa(x_k))) on U = [u_min, u_max], and at each of its N stages
        what the filter checks.

        Returns:
            (X (N+1, nx), kappa(x_k) before the filter and the clip (N, nu), the near-singular flags
            (N,), M^-1(x_k) (N, n, n), M^-1 (C dq + G)(x_k) (N, n)). From the first stage whose input
            the filter would change, or whose flag is set, the states are not the filtered law's: the
            caller continues from there (:meth:`LexMPC._filtered_nominal`).
        """
        R = self.references(grid)[2][: self.N]
        N, nx, nu, n = self.N, self.system.nx, self.system.nu, self.system.n
        Xs, Us, flags, Minv, drift = self._call("nominal_filtered", x0, R, np.tile(u_min, (N, 1)),
                                                np.tile(u_max, (N, 1)))
        X = np.vstack([x0[None, :], Xs.reshape(-1, nx)])
        return (X, Us.reshape(N, nu), flags.astype(bool), Minv.reshape(N, n, n).transpose(0, 2, 1),
                drift.reshape(N, n))

    def law_terms(self, x: np.ndarray, setpoints: dict) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray]:
        """(kappa(x) before any safety filter, the near-singular flag, M^-1, M^-1 (C dq + G)) at one
        state (``filtered`` horizons only).
        """
        u, flag = self._call("kappa", x, stack_references(self.hierarchy, setpoints))
        Minv, drift = self._call("model_terms", x)
        n = self.system.n
        return u, bool(flag[0]), Minv.reshape(n, n).T, drift

    def clf_rows(self, x: np.ndarray, grid: Grid, barriers: JointLimits | None = None) -> ClfRowsAt:
        """The CLF row terms of every task at x = x(t), the grid's first references (t_0 = t): what
        :class:`lexmpc.tasks.TaskSpace` gives the first-step rows, in one compiled call; with joint
        limits (``filtered`` horizons) their barrier rows too, from the compiled M^-1 and drift.

        Raises:
            SpecError: a reference of a task (its acceleration, say) is not finite at t.
        """
        r = self.references(grid)[2][0]
        if not np.all(np.isfinite(r)):
            for t, rows in self._reference_rows.items():
                if not np.all(np.isfinite(r[rows])):
                    raise SpecError(f"setpoints.{t}", f"is not finite at t = {grid.t[0]:g} s")
        LgV, psi0 = self._call("clf_rows", x, r)
        barrier_rows = None
        if barriers is not None and barriers.count:
            n = self.system.n
            Minv, drift = self._call("model_terms", x)
            barrier_rows = barriers.rows_at(x[:n], x[n:], Minv.reshape(n, n).T, drift)
        return ClfRowsAt(self._task_index, LgV.reshape(self.system.nu, -1).T, psi0, barrier_rows)

    def shifted(self, x0: np.ndarray, U_rest: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray] | None:
        """(U, X) of the shifted warm start in one call (``has_shift``): U = (u_1..u_{N-1}, kappa(x_{N-1}))
        from the previous solution's U_rest = u_1..u_{N-1} (N-1, nu), X its rollout from x0; None where
        the compiled law flags x_{N-1} as near-singular (the caller then takes the numpy law there).
        """
        r = self.references(grid)[2][self.N - 1]
        Xs, u_tail, flag = self._call("shifted", x0, U_rest, r)
        if flag[0]:
            return None
        nx = self.system.nx
        X = np.empty((self.N + 1, nx))
        X[0] = x0
        X[1:] = Xs.reshape(-1, nx)
        return np.vstack([U_rest, u_tail[None, :]]), X

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Phi(x, u): one interval of the model (``filtered`` horizons only)."""
        return self._call("phi", x, u)[0]

    def kappa(self, t: float, x: np.ndarray, setpoints: dict) -> np.ndarray:
        """kappa(x) of the nominal law at one state (the law's signature); numpy where near-singular."""
        u, flag = self._call("kappa", x, stack_references(self.hierarchy, setpoints))
        if flag[0]:
            self.numpy_law_evaluations += 1
            return self._law.kappa(t, x, setpoints)
        return u

    def jacobians(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi (N, nx), A (N, nx, nx), B (N, nx, nu)) at the N stages (x_k, u_k)."""
        nx, nu, N = self.system.nx, self.system.nu, U.shape[0]
        Phi, A, B = self._call("jacobians", X, U)       # A: (nx, N nx) column-major = [k, j, i]
        return Phi.reshape(N, nx), A.reshape(N, nx, nx).transpose(0, 2, 1), B.reshape(N, nu, nx).transpose(0, 2, 1)

    def supports(self, task: Task) -> bool:
        """True when ``task`` is one of the compiled tasks."""
        return self._task_ids.get(task.name) == id(task)

    def references(self, grid: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Y_d, dY_d of every task stacked, (N+1, sum m); the nominal law's r_k, (N+1, n_r)) of a
        horizon, stacked once and kept in ``grid.cache``.
        """
        cached: Any = grid.cache.get(self)
        if cached is None:
            names = self._names
            YD = np.hstack([grid.yd[n] for n in names])
            DYD = np.hstack([grid.dyd[n] for n in names])
            R = np.hstack([a for n in names for a in (grid.yd[n], grid.dyd[n], grid.ddyd[n])]) \
                if grid.ddyd else None
            cached = grid.cache[self] = (YD, DYD, R)
        return cached

    def etas(self, X: np.ndarray, grid: Grid, k: slice | int, jacobian: bool = True) -> tuple[np.ndarray, ...]:
        """Eta of every task stacked at X (one state, or the N stages ``k`` of the grid): (eta, E)
        with shapes (2 sum m,) and (2 sum m, nx), or (N, 2 sum m) and (N, 2 sum m, nx); without
        ``jacobian`` eta alone.
        """
        YD, DYD, _ = self.references(grid)
        nx = self.system.nx
        if X.ndim == 1:
            eta, E = self._call("etas", X, YD[k], DYD[k])
            return (eta, E.reshape(nx, -1).T) if jacobian else (eta,)
        if X.shape[0] != self.N:
            raise ValueError("CompiledHorizon.etas: one state or N stages")
        if not jacobian:
            return (self._call("eta_values_N", X, YD[k], DYD[k])[0].reshape(self.N, -1),)
        eta, E = self._call("etas_N", X, YD[k], DYD[k])
        return eta.reshape(self.N, -1), E.reshape(self.N, nx, -1).transpose(0, 2, 1)

    def terminal(self, x: np.ndarray, grid: Grid) -> np.ndarray:
        """V_l(x_N) of every task at one state x (against the grid's last references)."""
        YD, DYD, _ = self.references(grid)
        return self._call("terminal", x, YD[-1], DYD[-1])[0]


_CACHE: dict[tuple, CompiledHorizon | None] = {}


def build_compiled_horizon(system: System, hierarchy: Hierarchy, N: int, h: float, substeps: int,
                           nominal: bool = True, compile_c: bool | None = None,
                           filtered: bool = False) -> tuple[CompiledHorizon | None, str]:
    """The :class:`CompiledHorizon` of a configuration, or (None, why) when it cannot be built.

    Kept per (system, hierarchy, N, h, substeps, nominal) object identity within a process, so that
    several controllers on the same problem build it once.
    """
    key = (id(system), id(hierarchy), N, h, substeps, nominal, compile_c, filtered)
    try:
        import casadi  # noqa: F401
    except ImportError:
        return None, "casadi is not installed (pip install 'lexmpc[fast]')"
    why = symbolic_reason(system, hierarchy)
    if why:
        return None, why
    if key not in _CACHE:
        try:
            _CACHE[key] = CompiledHorizon(system, hierarchy, N, h, substeps, nominal, compile_c, filtered=filtered)
        except TooLarge as exc:
            return None, str(exc)
        except Exception as exc:        # a symbolic form that fails to build: numpy stays
            log.warning("the compiled horizon could not be built (%s: %s); using numpy", type(exc).__name__, exc)
            return None, f"building it failed ({type(exc).__name__}: {exc})"
    return _CACHE[key], ""
