"""The level SQP compiled whole (the realtime and codegen modes' default where it can run): level_sqp.c,
the model numerics and DAQP in one library.

The Python loop, :func:`lexmpc.controllers.mpc.sqp.solve_sqp`, runs around compiled model functions and
a QP solver: a few dozen calls per iteration. Here the loop itself is C (``level_sqp.c``, compiled once
per machine and linked to DAQP's C library): the linearization, the QP (on a working set of its rows
first, its Hessian factored along the horizon by a Riccati recursion, level_sqp.c's ``structured_qp``;
condensed into the dense QP where the working set does not answer, which is solved on its own working
set, by a QR that does not square the rows' condition, and by DAQP whole where that does not answer
either), the merit and the
backtracking line search, calling the horizon's generated
model functions (:class:`lexmpc.controllers.mpc.compiled_horizon.CompiledHorizon`) from C through
their entry points in the horizon's library. One call solves
a level's SQP and, when its result breaks a terminal bound, moves it back towards the warm start
(as level_nlp.restore_feasibility), and it chooses its warm start: the plan of the level above, or
the shifted previous solution where that one meets every constraint and costs less (the rule of
``MPCLevel._pick_warm_start``, on the merit it evaluates anyway). The rows at x(t) and the levels in
turn stay in Python (lexmpc/controllers/mpc/level.py), as in every mode.

It is the same maths as the Python loop on the condensed QP with DAQP (condensed_qp.py, sqp.py,
level_nlp.py), summed in another order, so the two agree to rounding at a step
(tests/test_native_sqp.py), not bit for bit over a closed loop. ``LexMPC(..., compiled_sqp=False)``
keeps the Python loop.

What it takes: the compiled numerics in generated C, CasADi's DAQP (the casadi wheel ships the
library and its headers) and the condensed QP's size (N nu <= CONDENSED_MAX_INPUTS); the input rates'
cost and bounds and the joint limits along the horizon are in (their first-step barrier rows come with
the hard rows, as in every mode). :func:`native_reason` says why not; the realtime mode then
runs the Python loop, and the codegen mode its CVXPYgen-generated OSQP (lexmpc/qp/codegen.py).
"""

from __future__ import annotations

import ctypes
import math
import time
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...model.compiled import compile_source, compiler
from ...qp.dense import DAQP_EXITS
from ...qp.settings import DENSE_SETTINGS
from ...qp.solver import CONDENSED_MAX_INPUTS
from ..base import Status
from ..rows import FirstStepRows
from .level_nlp import RESTORE_ALPHAS
from .modes import SQPSettings
from .sqp import LevelSolution

if TYPE_CHECKING:
    from ...tasks.task import Task
    from ..rates import InputRates
    from .compiled_horizon import CompiledHorizon
    from .level_nlp import LevelNLP

#: the C source of the loop, next to this file
SOURCE = Path(__file__).with_name("level_sqp.c")
#: the generated model functions level_sqp.c calls by name
MODEL_FUNCTIONS = ("rollout", "jacobians", "etas", "etas_N", "eta_values_N", "terminal")
#: level_sqp.c's status codes
_STATUS = {0: Status.CONVERGED, 1: Status.MAX_ITER, 2: Status.STALLED, 3: Status.PARTIAL, 4: Status.DEADLINE,
           5: Status.SOLVER_FAILED}
#: level_sqp.c's reasons for a failed QP (besides DAQP's exit flag)
_WHY = {2: ("bad_data", "the dense QP's data are not finite"),
        3: ("non_finite", "DAQP returned a non-finite solution"),
        4: ("model_error", "a compiled model function failed")}

_double = ctypes.POINTER(ctypes.c_double)
_int = ctypes.POINTER(ctypes.c_int)


#: the names DAQP's shared library has in the casadi wheels (Linux, macOS)
DAQP_LIBRARIES = ("libdaqp.so", "libdaqp.dylib")


def daqp_library(folder: Path) -> Path | None:
    """DAQP's shared library in ``folder`` (the casadi wheel's), or None."""
    return next((folder / name for name in DAQP_LIBRARIES if (folder / name).is_file()), None)


def daqp_location() -> tuple[Path, Path] | None:
    """(the folder of DAQP's headers, the folder of libdaqp) in the casadi wheel, or None."""
    try:
        import casadi
    except ImportError:
        return None
    root = Path(casadi.__file__).parent
    include = root / "include" / "daqp"
    return (include, root) if (include / "api.h").is_file() and daqp_library(root) is not None else None


def native_reason(compiled: CompiledHorizon | None, inputs: int) -> str:
    """Why the level SQP cannot be compiled whole for this configuration ("" when it can)."""
    if compiled is None:
        return "the model numerics are not compiled"
    if compiled.backend != "c":
        return f"the model numerics run in CasADi's virtual machine ({compiled.reason})"
    if inputs > CONDENSED_MAX_INPUTS:
        return f"N nu = {inputs} inputs is above the condensed QP's {CONDENSED_MAX_INPUTS}"
    if compiler() is None:
        return "no C compiler (or LEXMPC_COMPILE=0)"
    if daqp_location() is None:
        return "the casadi wheel has no DAQP library"
    if compiled.library is None:
        return "the compiled horizon has no library"
    missing = [f for f in MODEL_FUNCTIONS if f not in compiled.function_sizes]
    if missing:
        return f"the compiled horizon lacks {', '.join(missing)}"
    expected = model_sizes(compiled)
    wrong = [f for f in MODEL_FUNCTIONS if compiled.function_sizes[f] != expected[f]]
    if wrong:
        return f"the compiled horizon's {', '.join(wrong)} have other sizes than level_sqp.c reads"
    return ""


def model_sizes(compiled: CompiledHorizon) -> dict[str, tuple[tuple[int, ...], tuple[int, ...]]]:
    """The sizes of the inputs and outputs level_sqp.c gives and reads for each of MODEL_FUNCTIONS."""
    system = compiled.system
    N, nx, nu = compiled.N, system.nx, system.nu
    m_all = sum(t.dim for t in compiled.tasks)
    ne = 2 * m_all
    refs = (nx, m_all, m_all)
    return {"rollout": ((nx, N * nu), (N * nx,)),
            "jacobians": ((N * nx, N * nu), (N * nx, N * nx * nx, N * nx * nu)),
            "etas": (refs, (ne, ne * nx)),
            "etas_N": ((N * nx, N * m_all, N * m_all), (N * ne, N * ne * nx)),
            "eta_values_N": ((N * nx, N * m_all, N * m_all), (N * ne,)),
            "terminal": (refs, (len(compiled.tasks),))}


_SQP: list[ctypes.CDLL] = []
_MODELS: dict[str, tuple[ctypes.CDLL, np.ndarray]] = {}


def _library() -> ctypes.CDLL:
    """The compiled SQP (level_sqp.c linked to DAQP; built once per machine, cached on disk)."""
    if not _SQP:
        where = daqp_location()
        if where is None:
            raise RuntimeError("the casadi wheel has no DAQP library")
        include, libdir = where
        library = daqp_library(libdir)
        assert library is not None                 # daqp_location found it
        path = compile_source(SOURCE, "level_sqp", (include,), (f"-L{libdir}", "-ldaqp", f"-Wl,-rpath,{libdir}"),
                              depends=(*sorted(include.glob("*.h")), library))
        lib = ctypes.CDLL(str(path))
        lib.lexmpc_sqp_new.restype = ctypes.c_void_p
        lib.lexmpc_sqp_new.argtypes = [_int, _double, _int, _double, _double, _int, _int, _int, _double, _double,
                                       _double, _double, _double, _double, _double, _double, _double,
                                       ctypes.c_void_p]
        lib.lexmpc_sqp_free.argtypes = [ctypes.c_void_p]
        lib.lexmpc_sqp_solve.restype = ctypes.c_int
        # the solve's arrays by address (its buffers are kept, their addresses computed once)
        lib.lexmpc_sqp_solve.argtypes = [ctypes.c_void_p, *([ctypes.c_void_p] * 13), ctypes.c_double,
                                         *([ctypes.c_void_p] * 9)]
        _SQP.append(lib)
    return _SQP[0]


def _entry_points(library: Path) -> np.ndarray:
    """The addresses of f, f_work, f_checkout and f_release of each of MODEL_FUNCTIONS in a horizon's
    library (level_sqp.c calls them), kept with the loaded library.
    """
    key = str(library)
    if key not in _MODELS:
        lib = ctypes.CDLL(key)
        addresses = [ctypes.cast(getattr(lib, name + suffix), ctypes.c_void_p).value or 0
                     for name in MODEL_FUNCTIONS for suffix in ("", "_work", "_checkout", "_release")]
        _MODELS[key] = (lib, np.array(addresses, np.uintp))
    return _MODELS[key][1]


def _fill_plan(buffer: np.ndarray, plan: tuple[np.ndarray, np.ndarray] | None) -> None:
    """A plan argument of lexmpc_sqp_solve, [given, U (N, nu), X (N+1, nx)], from (U, X) or None."""
    if plan is None:
        buffer[0] = 0.0
        return
    m = plan[0].size
    buffer[0] = 1.0
    buffer[1:1 + m] = plan[0].ravel()
    buffer[1 + m:] = plan[1].ravel()


def _ptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(_double)


def _iptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(_int)


class NativeLevelSQP:
    """One level's SQP as one call into level_sqp.c (module docstring).

    Args:
        compiled: the compiled horizon whose model functions the library calls (its N, h and system).
        sqp: the mode's SQP settings (iterations, tolerance, backtracking steps).
        cost_tasks: the level's cost tasks I_p u J_p.
        tasks: the tasks with terminal bounds (every task).
        n_hard: the number of hard first-step rows.
        slack_weights: nu_j of the soft rows.
        phi: the input weight phi of (62).
        h: the interval [s].
        rates: the input rates (their cost and bounds), or None.
        structured: the QPs factored along the horizon (level_sqp.c's ``structured_qp``, a Riccati
            recursion; with input rates on the state augmented by the previous input) instead of
            condensed into the dense Hessian.
        limits: the joint limits along the horizon, (S, b) of S x_k <= b, k = 1..N
            (:meth:`lexmpc.limits.JointLimits.state_rows`), or None.
        n_barrier: the first hard rows that are the joint limits' barrier rows at x(t).

    Attributes:
        structured: the QPs are solved in the horizon's structure.
    """

    def __init__(self, compiled: CompiledHorizon, sqp: SQPSettings, cost_tasks: list[Task], tasks: list[Task],
                 n_hard: int, slack_weights: np.ndarray, phi: float, h: float, rates: InputRates | None = None,
                 structured: bool = True, limits: tuple[np.ndarray, np.ndarray] | None = None,
                 n_barrier: int = 0):
        self._lib = _library()
        if compiled.library is None:
            raise ValueError("NativeLevelSQP: the compiled horizon has no library (CasADi's virtual machine)")
        self._model = _entry_points(compiled.library)
        system = compiled.system
        self.compiled, self.nx, self.nu, self.N = compiled, system.nx, system.nu, compiled.N
        rows = compiled.rows
        cost_rows = np.concatenate([np.arange(rows[t.name].start, rows[t.name].stop) for t in cost_tasks]
                                   ).astype(np.intc) if cost_tasks else np.zeros(0, np.intc)
        weights = np.concatenate([np.full(2 * t.dim, t.cost_weight * h) for t in cost_tasks]) \
            if cost_tasks else np.zeros(0)
        names = [t.name for t in compiled.tasks]
        self.nt = len(tasks)
        self.structured = bool(structured)
        self.n_hard, self.n_soft = n_hard, np.size(slack_weights)
        sizes = np.array([self.N, self.nx, self.nu, sum(2 * t.dim for t in compiled.tasks),
                          sum(t.dim for t in compiled.tasks), cost_rows.size, self.nt, self.n_hard, self.n_soft,
                          sqp.max_iter, sqp.max_backtracks, rates is not None,
                          self.structured, 0 if limits is None else len(limits[1]), n_barrier], np.intc)
        scalars = np.array([phi * h, sqp.tol, DENSE_SETTINGS["DAQP"]["primal_tol"], h])
        t_start = np.array([rows[t.name].start for t in tasks], np.intc)
        t_dim = np.array([2 * t.dim for t in tasks], np.intc)
        t_order = np.array([names.index(t.name) for t in tasks], np.intc)
        t_P = np.concatenate([np.ravel(t.clf.P_eps) for t in tasks]).astype(float)
        t_L = np.concatenate([np.ravel(t.clf.L_eps) for t in tasks]).astype(float)
        u_min, u_max = (np.ascontiguousarray(b, float) for b in system.input_bounds())
        slack = np.ascontiguousarray(slack_weights, float)
        rate_w = np.zeros(self.nu) if rates is None else np.ascontiguousarray(rates.weight, float)
        # the rate bounds' step r h per input (inf: not bounded)
        rate_h = np.full(self.nu, np.inf) if rates is None else np.where(rates.bounded, rates.max * h, np.inf)
        S, b_lim = (np.zeros((0, self.nx)), np.zeros(0)) if limits is None else limits
        S, b_lim = np.ascontiguousarray(S, float), np.ascontiguousarray(b_lim, float)
        if S.shape != (b_lim.size, self.nx):
            raise ValueError(f"NativeLevelSQP: limits S of shape {S.shape}, expected ({b_lim.size}, {self.nx})")
        handle = self._lib.lexmpc_sqp_new(_iptr(sizes), _ptr(scalars), _iptr(cost_rows), _ptr(np.sqrt(weights)),
                                          _ptr(weights), _iptr(t_start), _iptr(t_dim), _iptr(t_order), _ptr(t_P),
                                          _ptr(t_L), _ptr(u_min), _ptr(u_max), _ptr(slack), _ptr(rate_w),
                                          _ptr(np.ascontiguousarray(rate_h, float)), _ptr(S), _ptr(b_lim),
                                          self._model.ctypes.data)
        if not handle:
            raise MemoryError("level_sqp.c could not allocate its work arrays")
        self._handle = handle
        self._finalizer = weakref.finalize(self, self._lib.lexmpc_sqp_free, ctypes.c_void_p(handle))
        self.max_iter = sqp.max_iter
        N, nx, nu, m_all = self.N, self.nx, self.nu, int(sizes[4])
        #: the solve's buffers, in lexmpc_sqp_solve's order (x0 .. start, then U .. U_iter)
        self._in: dict[str, np.ndarray] = {
            "x0": np.zeros(nx), "YD": np.zeros((N + 1, m_all)), "DYD": np.zeros((N + 1, m_all)),
            "Gh": np.zeros((self.n_hard, nu)), "hh": np.zeros(self.n_hard), "Gs": np.zeros((self.n_soft, nu)),
            "hs": np.zeros(self.n_soft), "Vbar": np.zeros(self.nt), "rate_step": np.zeros(3 + 3 * nu),
            "tol": np.zeros(self.nt), "alphas": np.array([len(RESTORE_ALPHAS), *RESTORE_ALPHAS], float),
            "alt": np.zeros(1 + N * nu + (N + 1) * nx), "start": np.zeros(1 + N * nu + (N + 1) * nx)}
        self._out: dict[str, np.ndarray] = {
            "U": np.zeros((N, nu)), "X": np.zeros((N + 1, nx)), "mu": np.zeros(self.nt), "V": np.zeros(self.nt),
            "steps": np.zeros(sqp.max_iter), "merits": np.zeros(sqp.max_iter), "info": np.zeros(5, np.intc),
            "times": np.zeros(8), "U_iter": np.zeros((N, nu))}
        self._addresses = ([a.ctypes.data for a in self._in.values()], [a.ctypes.data for a in self._out.values()])
        #: the last solve's times [s]: linearization and condensing, DAQP, line search
        self.parts = (0.0, 0.0, 0.0)
        #: the QPs of the last solve answered on a working set of rows, and by DAQP on the whole QP
        self.qp_counts = (0, 0)
        #: of those on a working set, the ones the Riccati path condensed first: its Gram factor's answer
        #: failed the KKT check, and the dense path's QR (which does not square the rows' condition) took them
        self.qp_condensed = 0
        #: the last solve started from the alternative warm start it was given
        self.took_alternative = False

    def solve(self, nlp: LevelNLP, rows: FirstStepRows, U0: np.ndarray, X0: np.ndarray,
              multipliers0: np.ndarray | None = None, deadline: float | None = None,
              alternative: tuple[np.ndarray, np.ndarray] | None = None,
              start: tuple[np.ndarray, np.ndarray] | None = None) -> LevelSolution:
        """The level's SQP from the feasible warm start (U0, X0): :func:`lexmpc.controllers.mpc.sqp.solve_sqp`'s
        loop and result, on the compiled numerics. Never raises on a failed QP (its status says so).

        With an ``alternative`` (U, X), the shifted warm start, the loop starts from it instead where it
        meets every constraint and costs less (the rule of ``MPCLevel._pick_warm_start``, applied in C);
        :attr:`took_alternative` says whether it did. With a ``start`` (U, X), this step's own iterate to go
        on from (``MPCLevel``'s rescue), the SQP starts from it, the warm start (U0, X0) still the
        restoration's anchor.

        Args:
            nlp: the level's problem on this step's horizon (its references, x(t) and terminal bounds).
            rows: the level's first-step rows at x(t).
            U0: the warm start (N, nu), feasible for every constraint.
            X0: its rollout (N+1, nx).
            multipliers0: the terminal multipliers the curvature starts from (the previous step's).
            deadline: a ``time.perf_counter()`` instant after which no new iteration starts.
            alternative: the shifted warm start (U (N, nu), X (N+1, nx)), not yet checked, or None.
            start: an iterate (U (N, nu), X (N+1, nx)) to go on from, or None.
        """
        if nlp.compiled is not self.compiled:
            raise ValueError("NativeLevelSQP.solve: the level's problem is not on this compiled horizon")
        YD, DYD, _ = self.compiled.references(nlp.grid)
        b, o = self._in, self._out
        # with input rates the hard rows go in scaled to unit normals, as in the condensed QP
        Gh, hh = (rows.Gh, rows.hh) if nlp.rates is None else rows.unit_hard_rows()
        if np.shape(Gh) != b["Gh"].shape or np.shape(rows.Gs) != b["Gs"].shape:
            raise ValueError(f"NativeLevelSQP.solve: rows of shapes {np.shape(Gh)} and {np.shape(rows.Gs)}, "
                             f"expected {b['Gh'].shape} and {b['Gs'].shape}")
        b["x0"][:], b["YD"][:], b["DYD"][:] = nlp.x0, YD, DYD
        b["Gh"][:], b["hh"][:], b["Gs"][:], b["hs"][:] = Gh, hh, rows.Gs, rows.hs
        b["Vbar"][:], b["tol"][:] = nlp.V_bound, nlp.tol
        rates, rs = nlp.rates, b["rate_step"]
        rs[:] = 0.0
        if rates is not None and rates.u_prev is not None:      # the first-step rate term
            rs[0], rs[1], rs[2:2 + self.nu] = 1.0, rates.dt, rates.u_prev
        if rates is not None and rates.rates.has_bounds:        # the box of u_0 the rate bounds allow
            lo, hi = rates.first_box_finite()
            rs[2 + self.nu], rs[3 + self.nu:3 + 2 * self.nu], rs[3 + 2 * self.nu:] = 1.0, lo, hi
        o["U"][:], o["X"][:] = U0, X0
        _fill_plan(b["alt"], alternative)
        _fill_plan(b["start"], start)
        o["mu"][:] = 0.0 if multipliers0 is None else multipliers0
        budget = -1.0 if deadline is None else max(deadline - time.perf_counter(), 0.0)
        ins, outs = self._addresses
        self._lib.lexmpc_sqp_solve(self._handle, *ins, budget, *outs)
        code, it, exitflag, why, took = o["info"].tolist()
        self.took_alternative = bool(took)
        times = o["times"]
        self.parts = (float(times[1]), float(times[2]), float(times[3]))
        self.qp_counts = (int(times[5]), int(times[6]))
        self.qp_condensed = int(times[7])
        status = _STATUS[code]
        solver_status = reason = ""
        failures = 0
        if status in (Status.SOLVER_FAILED, Status.PARTIAL):
            failures = 1
            if why == 1:
                solver_status = DAQP_EXITS.get(exitflag, f"exitflag_{exitflag}")
                reason = f"DAQP: {solver_status}"
            else:
                solver_status, reason = _WHY.get(why, ("solver_error", "the compiled SQP failed"))
        n_rec = min(it, self.max_iter)          # the iterations whose QP was solved
        alpha = float(times[4])
        X, V = o["X"].copy(), o["V"].copy()
        if all(map(math.isfinite, V.tolist())):
            nlp.know_terminal_values(X, V)      # the same compiled terminal function, the same x_N
        return LevelSolution(U=o["U"].copy(), X=X, V_terminal=V, status=status,
                             iterations=it, qp_time=float(times[0]), step_norms=[float(v) for v in o["steps"][:n_rec]],
                             merits=[float(v) for v in o["merits"][:n_rec]], multipliers=o["mu"].copy(),
                             solver_status=solver_status, solver_reason=reason, qp_failures=failures,
                             restored_alpha=None if alpha < 0.0 or not status.usable else alpha,
                             iterate=o["U_iter"].copy() if 0.0 <= alpha < 1.0 and status.usable else None)
