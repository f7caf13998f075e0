"""The first-step rows of every level, linear in u (x(t) is measured), shared by the pointwise CLF-QP
(14)-(15) and the MPC levels (17)-(18).

For level p (1-based) of a hierarchy with levels L_1..L_k:

    p = 1:   L_f V_i + L_g V_i u + sigma_i <= 0             for i in I_1 = L_1          (hard)
    p >= 2:  L_g V_i u <= L_g V_i u*_{p-1} + tol            for i in I_p = L_1..L_p     (16) (hard)
    all p:   L_f V_j + L_g V_j u + sigma_j <= delta_j       for j in J_p = L_{p+1}      (soft)

(the paper's (15) and (18) carry index typos here; see docs/paper-errata.md). ``tol`` is
:data:`PRIORITY_TOL`, a small relaxation that keeps (16) well posed when L_g V_i -> 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PRIORITY_TOL = 1e-9


def n_levels_solved(hierarchy) -> int:
    """Algorithm 1 and (14)-(15) solve k - 1 problems (one when there is a single level)."""
    return max(len(hierarchy.levels) - 1, 1)


def hard_tasks(hierarchy, p: int) -> list:
    return list(hierarchy.levels[0]) if p == 1 else [t for lv in hierarchy.levels[:p] for t in lv]


def soft_tasks(hierarchy, p: int) -> list:
    return list(hierarchy.levels[p]) if p < len(hierarchy.levels) else []


@dataclass
class Rows:
    """G_h u <= h_h (hard) and G_s u - delta <= h_s (soft) for one level at one state."""

    Gh: np.ndarray
    hh: np.ndarray
    Gs: np.ndarray
    hs: np.ndarray


def first_step_rows(ts, hierarchy, p: int, u_prev: np.ndarray | None, barriers=None) -> Rows:
    """Rows of level p at the task space ``ts`` (a :class:`lexmpc.taskspace.TaskSpace`).

    ``barriers`` (a :class:`lexmpc.barriers.JointLimits`) adds its rows first, hard, at every level.
    """
    hard = hard_tasks(hierarchy, p)
    R = [ts.rows[t.name] for t in hard]
    Gh = np.array([r.LgV for r in R]).reshape(len(R), -1)
    if p == 1:
        hh = np.array([-(r.LfV + r.sigma) for r in R])
    else:
        hh = Gh @ u_prev + PRIORITY_TOL * (1.0 + np.abs(Gh @ u_prev))
    S = [ts.rows[t.name] for t in soft_tasks(hierarchy, p)]
    Gs = np.array([r.LgV for r in S]).reshape(len(S), Gh.shape[1])
    hs = np.array([-(r.LfV + r.sigma) for r in S])
    if barriers is not None and barriers.count:
        Gb, hb = barriers.rows(ts)
        Gh, hh = np.vstack([Gb, Gh]), np.concatenate([hb, hh])
    return Rows(Gh, hh, Gs, hs)
