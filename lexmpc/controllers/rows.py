"""The first-step rows of every level, linear in u (x(t) is measured), shared by the pointwise CLF-QP
(14)-(15) and the MPC levels (17)-(18).

For level p (1-based) of a hierarchy with levels L_1..L_k:

    p = 1:   L_f V_i + L_g V_i u + sigma_i <= 0             for i in I_1 = L_1          (hard)
    p >= 2:  L_g V_i u <= L_g V_i u*_{p-1} + tol            for i in I_p = L_1..L_p     (16) (hard)
    all p:   L_f V_j + L_g V_j u + sigma_j <= delta_j       for j in J_p = L_{p+1}      (soft)

(the paper's (15) and (18) carry index typos here; see docs/paper-errata.md). ``tol`` is
:data:`PRIORITY_TOL`, a small relaxation that keeps (16) well posed when L_g V_i -> 0. Joint limits
add their barrier rows first among the hard rows, at every level.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..limits.joint_limits import JointLimits
from ..tasks.hierarchy import Hierarchy
from ..tasks.task import Task
from ..tasks.taskspace import TaskSpace

PRIORITY_TOL = 1e-9


@dataclass
class FirstStepRows:
    """The rows of one level at one state, on the first input u = u(t).

    Attributes:
        Gh: hard rows, G_h u <= h_h (barrier rows first, then the tasks I_p), shape (n_hard, nu).
        hh: their bounds, shape (n_hard,).
        Gs: soft rows of the next level, G_s u - delta <= h_s, shape (n_soft, nu).
        hs: their bounds, shape (n_soft,).
    """

    Gh: np.ndarray
    hh: np.ndarray
    Gs: np.ndarray
    hs: np.ndarray

    def hard_residual(self, u: np.ndarray) -> float:
        """max_i (G_h u - h_h)_i: <= 0 when every hard row holds (-inf without hard rows)."""
        return float((self.Gh @ u - self.hh).max()) if self.hh.size else -np.inf

    def soft_residuals(self, u: np.ndarray) -> np.ndarray:
        """G_s u - h_s: the slack each soft row needs (> 0) or its margin (<= 0)."""
        return self.Gs @ u - self.hs

    def unit_hard_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The hard rows scaled to unit normals, D G_h u <= D h_h with D = diag(1 / |G_h,i|) (rows
        with |G_h,i| < 1e-12 as they are): the same set of inputs, with multipliers of order one.

        Near convergence L_g V_i -> 0, and a priority row (16) that the optimum presses against (the
        input-rate term does) has a multiplier growing as 1 / |L_g V_i|, which stalls OSQP.
        """
        norm = np.linalg.norm(self.Gh, axis=1)
        scale = 1.0 / np.where(norm > 1e-12, norm, 1.0)
        return self.Gh * scale[:, None], self.hh * scale


@dataclass(frozen=True)
class ClfRowsAt:
    """The CLF row terms (58) of every task at one state: L_g V_i and psi0_i = L_f V_i + sigma_i, so
    that task i's row reads L_g V_i u + psi0_i <= 0.

    Attributes:
        index: task name -> its row.
        LgV: L_g V of every task, (n_tasks, nu).
        psi0: L_f V + sigma of every task, (n_tasks,).
        barrier_rows: the joint limits' barrier rows (G, h) at the same state
            (:meth:`lexmpc.limits.JointLimits.rows_at` on the compiled M^-1 and drift), or None.
    """

    index: dict[str, int]
    LgV: np.ndarray
    psi0: np.ndarray
    barrier_rows: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def of(cls, ts: TaskSpace) -> ClfRowsAt:
        """The terms a numpy :class:`TaskSpace` computed (with its CLF rows)."""
        names = list(ts.rows)
        R = [ts.rows[n] for n in names]
        nu = ts.Minv.shape[0]
        return cls({n: i for i, n in enumerate(names)}, np.array([r.LgV for r in R]).reshape(len(R), nu),
                   np.array([r.LfV + r.sigma for r in R]))

    def take(self, tasks: Sequence[Task]) -> tuple[np.ndarray, np.ndarray]:
        """(L_g V, psi0) of ``tasks``, in their order: shapes (len(tasks), nu) and (len(tasks),)."""
        idx = [self.index[t.name] for t in tasks]
        if idx and idx == list(range(idx[0], idx[0] + len(idx))):   # consecutive (the hierarchy's order)
            return self.LgV[idx[0]:idx[0] + len(idx)], self.psi0[idx[0]:idx[0] + len(idx)]
        return self.LgV[idx], self.psi0[idx]


def first_step_rows(ts: TaskSpace | ClfRowsAt, hierarchy: Hierarchy, p: int, u_prev: np.ndarray | None,
                    barriers: JointLimits | None = None) -> FirstStepRows:
    """The rows of level p at the task space ``ts``.

    Args:
        ts: the task space at (t, x(t)), with its CLF rows, or those rows' terms alone (compiled,
            lexmpc/controllers/mpc/compiled_horizon.py; with joint limits, with their barrier rows).
        hierarchy: the tasks.
        p: the level, 1-based.
        u_prev: u*_{p-1}(t), the previous level's first input (p >= 2; ignored for p = 1).
        barriers: joint limits whose barrier rows come first, hard, at every level.

    Returns:
        The :class:`FirstStepRows`.
    """
    terms = ts if isinstance(ts, ClfRowsAt) else ClfRowsAt.of(ts)
    Gh, psi0 = terms.take(hierarchy.hard_tasks(p))
    if p == 1:
        hh = -psi0
    else:
        if u_prev is None:
            raise ValueError("first_step_rows: level p >= 2 needs u_prev, the previous level's input")
        hh = Gh @ u_prev + PRIORITY_TOL * (1.0 + np.abs(Gh @ u_prev))
    Gs, psi0_s = terms.take(hierarchy.soft_tasks(p))
    hs = -psi0_s
    if barriers is not None and barriers.count:
        if isinstance(ts, TaskSpace):
            Gb, hb = barriers.rows(ts)
        elif ts.barrier_rows is not None:
            Gb, hb = ts.barrier_rows
        else:
            raise ValueError("first_step_rows: joint limits need the task space or the barrier rows at x(t) "
                             "(ClfRowsAt.barrier_rows; their rows read M^-1)")
        Gh, hh = np.vstack([Gb, Gh]), np.concatenate([hb, hh])
    return FirstStepRows(Gh, hh, Gs, hs)
