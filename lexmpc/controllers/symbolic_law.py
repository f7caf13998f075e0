"""The nominal law (51) on CasADi symbols: the same maths as lexmpc/controllers/nominal.py and
lexmpc/controllers/stack.py, written so that it compiles (lexmpc/model/compiled.py).

The numpy stack builds orthonormal bases Z_p by an SVD per level. Symbolic code has no SVD, so the
compiled law uses the basis-free form of the same recursion, with K_p = L Z_p Z_p^T L^T
(M^-1 = L L^T, K_1 = M^-1):

    W_p        = J_p K_p J_p^T                           (= C_p C_p^T of the numpy stack, (33))
    u         += M K_p J_p^T tau_p                       (N_p J_p^T = L^-T Z_p Z_p^T L^T J_p^T, (35))
    tau_p      = W_p^sr (a_p - b_p - J_p M^-1 u)         (forward substitution of (39))
    K_{p+1}    = K_p - K_p J_p^T W_p^+ J_p K_p           (the rows of level p removed, (31))

W_p^sr applies :func:`lexmpc.controllers.stack.damped_gains` to the eigenvalues of W_p and W_p^+
inverts them: both are functions of the eigen-decomposition of the small symmetric W_p, in closed
form for levels of dimension 1 and 2. The eigenvalues that vanish at every state (directions the
levels above took: :func:`structural_zeros`, found once by the numpy stack) contribute nothing, as
the numpy stack's bases leave them out; a hierarchy with a level of dimension 3 or more keeps the
numpy law (:func:`compilable`) unless the levels above absorb that level entirely. Where another
eigenvalue falls below NEAR_SINGULAR s_ref (near a singularity) the compiled law raises a flag and
its callers evaluate that state with the numpy law, whose SVD-based bases keep (34) exact there. So
the compiled path is the numpy law to rounding everywhere (tests/test_compiled.py: 1e-8 on 1000
random states; strict priority to 1e-9 at generic states, at and near the stretched-arm singularity).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.symbolic import require_casadi, xdot_expr
from ..model.system import System
from ..tasks.hierarchy import Hierarchy
from ..tasks.task import Task
from .stack import DAMPING_THRESHOLD

#: the largest level dimension with a closed-form symmetric eigen-decomposition here
MAX_LEVEL_DIM = 2
#: a level whose smallest eigenvalue of W_p is below NEAR_SINGULAR s_ref is left to the numpy stack
NEAR_SINGULAR = 1e-6


def compilable(system: System, hierarchy: Hierarchy, zeros: list[int] | None = None) -> str:
    """Why the nominal law of ``system`` and ``hierarchy`` cannot be compiled ("" when it can);
    ``zeros``: the levels' structural zeros when the caller has them (:func:`structural_zeros`).
    """
    why = symbolic_reason(system, hierarchy)
    if why:
        return why
    zeros = structural_zeros(system, hierarchy) if zeros is None else zeros
    for p, (level, z) in enumerate(zip(hierarchy.levels, zeros), start=1):
        m = sum(t.dim for t in level)
        if m > MAX_LEVEL_DIM and not large_level_supported(m, z):
            return (f"level {p} has {m} dimensions with {m - z} left by the levels above (the compiled stack "
                    f"takes <= {MAX_LEVEL_DIM}, a 3-dimensional level, or one left)")
    return ""


def symbolic_reason(system: System, hierarchy: Hierarchy) -> str:
    """Why the system's state equation or a task output has no symbolic form ("" when all have)."""
    if not system.has_casadi_model:
        return f"the equations of {type(system).__name__} do not run on CasADi symbols ({system.casadi_reason})"
    for t in hierarchy.tasks:
        why = t.output.symbolic_reason(system.n)
        if why:
            return f"the output of task {t.name!r} does not run on CasADi symbols ({why})"
    return ""


def reference_size(hierarchy: Hierarchy) -> int:
    """The length of the stacked references r = (y_d, dy_d, ddy_d of every task, in hierarchy order)."""
    return sum(3 * t.dim for t in hierarchy.tasks)


def reference_rows(hierarchy: Hierarchy) -> dict[str, slice]:
    """Each task's rows (its y_d, dy_d, ddy_d) in the stacked references r."""
    rows, offset = {}, 0
    for t in hierarchy.tasks:
        rows[t.name] = slice(offset, offset + 3 * t.dim)
        offset += 3 * t.dim
    return rows


def split_references(hierarchy: Hierarchy, r: Any) -> dict[str, tuple[Any, Any, Any]]:
    """{task: (y_d, dy_d, ddy_d)} of the stacked references r (numbers or CasADi symbols)."""
    out, rows = {}, reference_rows(hierarchy)
    for t in hierarchy.tasks:
        start, m = rows[t.name].start, t.dim
        out[t.name] = (r[start:start + m], r[start + m:start + 2 * m], r[start + 2 * m:start + 3 * m])
    return out


def stack_references(hierarchy: Hierarchy, setpoints: dict) -> np.ndarray:
    """The stacked reference vector of one instant from {task: (y_d, dy_d, ddy_d)}."""
    return np.concatenate([np.concatenate([np.ravel(v) for v in setpoints[t.name]]) for t in hierarchy.tasks])


def output_terms(system: System, task: Task, q: Any, dq: Any) -> tuple[Any, Any, Any]:
    """(y, J, Jdot dq) of a task on symbols: J by CasADi's AD of h on symbols, Jdot dq = d(J dq)/dq dq."""
    ca = require_casadi()
    y = ca.vertcat(task.output.casadi_value(q))
    J = ca.jacobian(y, q)
    jdq = ca.mtimes(ca.jacobian(ca.mtimes(J, dq), q), dq)
    return y, J, jdq


def _min_norm(task: Task, eta: Any) -> Any:
    """Mu = -psi0 psi1 / |psi1|^2 if psi0 > 0 (and psi1 != 0), else 0 (47)-(50)."""
    ca = require_casadi()
    clf = task.clf
    psi0 = ca.bilin(ca.DM(clf.FtP_PF), eta, eta) + clf.c3 * ca.bilin(ca.DM(clf.P_eps), eta, eta)
    psi1 = ca.mtimes(ca.DM(clf.PG2).T, eta)
    nrm2 = ca.sumsqr(psi1)
    active = ca.logic_and(psi0 > 0, nrm2 > 0)
    return ca.if_else(active, -psi0 * psi1 / ca.if_else(active, nrm2, 1.0), ca.DM.zeros(task.dim))


def _eigen(W: Any, m: int) -> tuple[list[Any], list[Any]]:
    """Eigenvalues and spectral projectors of a symmetric m x m W (m = 1 or 2), in closed form."""
    ca = require_casadi()
    if m == 1:
        return [W[0, 0]], [ca.DM.eye(1)]
    a, b, c = W[0, 0], W[0, 1], W[1, 1]
    mean = 0.5 * (a + c)
    d = ca.sqrt(0.25 * (a - c) ** 2 + b * b)
    distinct = d > 1e-14 * (ca.fabs(mean) + 1e-300)
    E1 = ca.if_else(distinct, (W - (mean - d) * ca.DM.eye(2)) / ca.if_else(distinct, 2.0 * d, 1.0), ca.DM.eye(2))
    return [mean + d, mean - d], [E1, ca.DM.eye(2) - E1]


def _damped_gain(s: Any, s_t: Any) -> Any:
    """The scalar of :func:`lexmpc.controllers.stack.damped_gains` on one eigenvalue s."""
    ca = require_casadi()
    s = ca.fmax(s, 0.0)
    den = s * s + s_t * s_t * (1.0 - (s / s_t) ** 2)
    low = ca.if_else(den > 0, s / ca.if_else(den > 0, den, 1.0), 0.0)
    return ca.if_else(s >= s_t, 1.0 / ca.if_else(s >= s_t, s, 1.0), low)


def _lambda_max(S: Any, m: int) -> Any:
    ca = require_casadi()
    if m == 1:
        return S[0, 0]
    a, b, c = S[0, 0], S[0, 1], S[1, 1]
    return 0.5 * (a + c) + ca.sqrt(0.25 * (a - c) ** 2 + b * b)


def model_terms(system: System, x: Any) -> tuple[Any, Any, Any]:
    """(M, M^-1, -M^-1 (C dq + G)) on symbols, from the state equation on symbols (xdot = f + g u, g = [0; M^-1])."""
    ca = require_casadi()
    n = system.n
    u_sym = ca.SX.sym("u_probe", system.nu)
    ddq = xdot_expr(system, x, u_sym)[n:]
    Minv = ca.substitute(ca.jacobian(ddq, u_sym), u_sym, ca.DM.zeros(system.nu))
    drift = ca.substitute(ddq, u_sym, ca.DM.zeros(system.nu))
    return ca.inv(Minv), Minv, drift


def level_terms(system: System, hierarchy: Hierarchy, x: Any, r: Any,
                drift: Any = None) -> tuple[list, list, list]:
    """Per level: J_p, the wanted accelerations a_p = mu_p + ddy_d (min-norm commands (47)), and b_p (37);
    ``drift`` = -M^-1 (C dq + G) when the caller has it (default: from the state equation).
    """
    ca = require_casadi()
    n = system.n
    q, dq = x[:n], x[n:]
    if drift is None:
        _, _, drift = model_terms(system, x)
    refs = split_references(hierarchy, r)
    Js, accels, bs = [], [], []
    for level in hierarchy.levels:
        Jl, al, bl = [], [], []
        for t in level:
            y, J, jdq = output_terms(system, t, q, dq)
            yd, dyd, ddyd = refs[t.name]
            eta = ca.vertcat(y - yd, ca.mtimes(J, dq) - dyd)
            Jl.append(J)
            al.append(_min_norm(t, eta) + ddyd)
            bl.append(ca.mtimes(J, drift) + jdq)             # (37): -J M^-1 (C dq + G) + Jdot dq
        Js.append(ca.vertcat(*Jl))
        accels.append(ca.vertcat(*al))
        bs.append(ca.vertcat(*bl))
    return Js, accels, bs


def structural_zeros(system: System, hierarchy: Hierarchy, states: int = 5, seed: int = 0) -> list[int]:
    """Per level, how many eigenvalues of W_p vanish at every state (the directions the levels above
    take: the case study's third level has 1 of 1, N_3 = 0), found by the numpy stack at random states.
    """
    from ..tasks.taskspace import TaskSpace
    from .stack import NullSpaceStack
    rng = np.random.default_rng(seed)
    counts: list[int] | None = None
    refs = {t.name: (np.zeros(t.dim), np.zeros(t.dim), np.zeros(t.dim)) for t in hierarchy.tasks}
    for _ in range(states):
        x = np.concatenate([rng.uniform(-1.0, 1.0, system.n), rng.uniform(-1.0, 1.0, system.n)])
        ts = TaskSpace(system, hierarchy, 0.0, x, refs, clf_rows=False)
        Js = [np.vstack([ts.rows[t.name].J for t in level]) for level in hierarchy.levels]
        stack = NullSpaceStack(ts.Minv, Js)
        here = []
        for p, J in enumerate(Js):
            Wp = J @ ts.Minv @ stack.level_maps[p]              # J_p M^-1 N_p J_p^T = W_p
            s_ref = max(float(np.linalg.eigvalsh(J @ ts.Minv @ J.T)[-1]), np.finfo(float).tiny)
            here.append(int(np.sum(np.linalg.eigvalsh(0.5 * (Wp + Wp.T)) < 1e-9 * s_ref)))
        counts = here if counts is None else [min(a, b) for a, b in zip(counts, here)]
    return counts or [0] * len(hierarchy.levels)


def _symmetric3_extremes(W: Any) -> tuple[Any, Any]:
    """(largest, smallest) eigenvalue of a symmetric 3 x 3 W in closed form (the trigonometric solution
    of its characteristic cubic).
    """
    ca = require_casadi()
    p1 = W[0, 1] ** 2 + W[0, 2] ** 2 + W[1, 2] ** 2
    q = (W[0, 0] + W[1, 1] + W[2, 2]) / 3.0
    p2 = (W[0, 0] - q) ** 2 + (W[1, 1] - q) ** 2 + (W[2, 2] - q) ** 2 + 2.0 * p1
    p = ca.sqrt(p2 / 6.0)
    B = (W - q * ca.DM.eye(3)) / ca.if_else(p > 0, p, 1.0)
    r = ca.fmin(ca.fmax(ca.det(B) / 2.0, -1.0), 1.0)
    phi = ca.acos(r) / 3.0
    return q + 2.0 * p * ca.cos(phi), q + 2.0 * p * ca.cos(phi + 2.0 * np.pi / 3.0)


def large_level_supported(m: int, zeros: int) -> bool:
    """True when a level of dimension m > 2 with ``zeros`` structural zeros compiles: one eigenvalue
    left (the others taken by the levels above), or a 3-dimensional level with none taken.
    """
    return m - zeros <= 1 or (m == 3 and zeros == 0)


def _large_level(W: Any, JMJ: Any, m: int, z: int, damping_threshold: float) -> tuple[Any, Any, Any]:
    """(W^sr, W^+, flag) of a level of dimension m > 2 (:func:`large_level_supported`).

    Only the regular case is compiled: every non-structural eigenvalue of W above the damping threshold
    damping_threshold s_ref, where W^sr = W^+ (the inverse on the level's own directions); a state with
    an eigenvalue below it (the damped region near a singularity) is flagged for the numpy stack.
    With one eigenvalue left, lambda = tr W and W^+ = W / lambda^2; s_ref = lambda_max(J M^-1 J^T) is
    bounded above by its trace there (the flag then errs on the side of numpy). A 3 x 3 level has its
    eigenvalues in closed form and W^+ = W^-1.
    """
    ca = require_casadi()
    if m - z <= 1:
        lam = ca.trace(W)
        s_t = damping_threshold * ca.fmax(ca.trace(JMJ), np.finfo(float).tiny)
        regular = lam >= s_t
        pinv = W / ca.if_else(regular, lam * lam, 1.0)
        return pinv, pinv, ca.logic_not(regular)
    s_ref = ca.fmax(_symmetric3_extremes(JMJ)[0], np.finfo(float).tiny)
    lam_min = _symmetric3_extremes(W)[1]
    regular = lam_min >= damping_threshold * s_ref
    inv = ca.inv(ca.if_else(regular, W, ca.DM.eye(3)))
    return inv, inv, ca.logic_not(regular)


def stack_solve_expr(M: Any, Minv: Any, Js: list, accels: list, bs: list, zeros: list[int] | None = None,
                     damping_threshold: float = DAMPING_THRESHOLD) -> tuple[Any, Any]:
    """(u, near_singular) of the stack's forward substitution (module docstring) for ``accels``.

    ``zeros[p]`` eigenvalues of W_p (the smallest) vanish structurally (:func:`structural_zeros`):
    directions the levels above took, which contribute nothing, as in the numpy stack.
    ``near_singular`` is 1 where another eigenvalue lies below NEAR_SINGULAR s_ref: there the
    basis-free removal K_p J^T W^+ J K_p divides by a small eigenvalue and loses the exactness of
    (34), so the caller evaluates that state with the numpy stack instead.
    """
    ca = require_casadi()
    u = ca.DM.zeros(M.shape[0])
    K = Minv
    flag = ca.DM(0)
    zeros = [0] * len(Js) if zeros is None else zeros
    for J, a, b, z_p in zip(Js, accels, bs, zeros):
        m = J.shape[0]
        if z_p == m:                               # absorbed by the levels above: nothing left to do
            continue
        KJt = ca.mtimes(K, J.T)
        W = ca.mtimes(J, KJt)
        W = 0.5 * (W + W.T)
        if m > MAX_LEVEL_DIM:
            W_sr, W_pinv, near = _large_level(W, ca.mtimes([J, Minv, J.T]), m, z_p, damping_threshold)
            flag = ca.logic_or(flag, near)
            tau = ca.mtimes(W_sr, a - b - ca.mtimes([J, Minv, u]))
            u = u + ca.mtimes([M, KJt, tau])
            K = K - ca.mtimes([KJt, W_pinv, KJt.T])
            continue
        s_ref = ca.fmax(_lambda_max(ca.mtimes([J, Minv, J.T]), m), np.finfo(float).tiny)
        eig, proj = _eigen(W, m)               # largest first
        # the z_p smallest eigenvalues are structural zeros; any other one below NEAR_SINGULAR s_ref
        # is a near-singular direction: flagged for the numpy stack
        zero = [i >= m - z_p for i in range(m)]
        for s, z in zip(eig, zero):
            if not z:
                flag = ca.logic_or(flag, s < NEAR_SINGULAR * s_ref)
        s_t = damping_threshold * s_ref
        W_sr = sum((_damped_gain(s, s_t) * E for s, z, E in zip(eig, zero, proj) if not z), ca.DM.zeros(m, m))
        W_pinv = sum(((1.0 / ca.fmax(s, NEAR_SINGULAR * s_ref)) * E for s, z, E in zip(eig, zero, proj) if not z),
                     ca.DM.zeros(m, m))
        tau = ca.mtimes(W_sr, a - b - ca.mtimes([J, Minv, u]))
        u = u + ca.mtimes([M, KJt, tau])
        K = K - ca.mtimes([KJt, W_pinv, KJt.T])
    return u, flag


def kappa_expr(system: System, hierarchy: Hierarchy, x: Any, r: Any, zeros: list[int] | None = None,
               damping_threshold: float = DAMPING_THRESHOLD) -> Any:
    """U = kappa(x) of :class:`lexmpc.controllers.nominal.MinNormLaw` on symbols, clipped to U (51).

    Args:
        system: the model.
        hierarchy: the tasks.
        x: the state symbol (nx).
        r: the stacked references (:func:`stack_references`).
        zeros: the structural zeros of each level (default: :func:`structural_zeros`).
        damping_threshold: the stack's selective damping threshold.

    Returns:
        The SX expressions of u (nu) and of the near-singular flag (:func:`stack_solve_expr`).
    """
    ca = require_casadi()
    M, Minv, _ = model_terms(system, x)
    Js, accels, bs = level_terms(system, hierarchy, x, r)
    zeros = structural_zeros(system, hierarchy) if zeros is None else zeros
    u, flag = stack_solve_expr(M, Minv, Js, accels, bs, zeros, damping_threshold)
    u_min, u_max = system.input_bounds()
    return ca.fmin(ca.fmax(u, ca.DM(u_min)), ca.DM(u_max)), flag


def kappa_blocks(system: System, hierarchy: Hierarchy, zeros: list[int],
                 damping_threshold: float = DAMPING_THRESHOLD) -> Any:
    """The law of :func:`kappa_expr` as an MX function (x, r) -> (u, flag) of two SX blocks, for models
    too large to inline (lexmpc/model/symbolic_blocks.py):

        law_terms (x, r)                   -> M, M^-1 (LDL^T), J_p, a_p, b_p of every level
        stack     (M, M^-1, J_p, a_p, b_p) -> u clipped to U (51), the near-singular flag

    The maths is :func:`stack_solve_expr`'s on free symbols; only where M^-1 comes from differs (an
    LDL^T solve instead of the derivative of the state equation in u), which moves rounding alone.
    """
    from ..model.symbolic_blocks import inverse_dynamics_terms, inverse_mass
    ca = require_casadi()
    n, nx = system.n, system.nx
    x, r = ca.SX.sym("x", nx), ca.SX.sym("r", reference_size(hierarchy))
    _, _, M, bias = inverse_dynamics_terms(system, x)
    Minv, Minv_bias = inverse_mass(M, bias)
    Js, accels, bs = level_terms(system, hierarchy, x, r, drift=-Minv_bias)
    terms = ca.Function("law_terms", [x, r], [M, Minv, *Js, *accels, *bs])
    Ms, Minvs = ca.SX.sym("M", n, n), ca.SX.sym("Minv", n, n)
    J_in = [ca.SX.sym(f"J{p}", J.shape[0], n) for p, J in enumerate(Js)]
    a_in = [ca.SX.sym(f"a{p}", J.shape[0]) for p, J in enumerate(Js)]
    b_in = [ca.SX.sym(f"b{p}", J.shape[0]) for p, J in enumerate(Js)]
    u, flag = stack_solve_expr(Ms, Minvs, J_in, a_in, b_in, zeros, damping_threshold)
    u_min, u_max = system.input_bounds()
    u = ca.fmin(ca.fmax(u, ca.DM(u_min)), ca.DM(u_max))
    stack = ca.Function("stack", [Ms, Minvs, *J_in, *a_in, *b_in], [u, flag])
    xm, rm = ca.MX.sym("x", nx), ca.MX.sym("r", reference_size(hierarchy))
    return ca.Function("kappa", [xm, rm], stack.call(terms.call([xm, rm])))
