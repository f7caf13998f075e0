"""The MPC's modes: what each sets of the SQP (docs/realtime.md says what each guarantees).

The QP side of a mode (its solver, settings and path) is resolved by :func:`lexmpc.qp.resolve`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SQPSettings:
    """The SQP of one level: iteration cap, step tolerance and backtracking steps of the line search."""

    max_iter: int
    tol: float
    max_backtracks: int


#: mode -> its SQP settings; the same names as lexmpc.qp.MODE_SOLVERS
MODES = {
    "default": SQPSettings(max_iter=10, tol=1e-4, max_backtracks=8),
    "realtime": SQPSettings(max_iter=2, tol=1e-3, max_backtracks=8),
    "converged": SQPSettings(max_iter=100, tol=1e-6, max_backtracks=8),
    "reference": SQPSettings(max_iter=100, tol=1e-9, max_backtracks=8),
    "codegen": SQPSettings(max_iter=2, tol=1e-3, max_backtracks=8),
    # the real-time iteration: one QP per level on a condensing prepared before the state arrives;
    # these settings are those of the steps that have no preparation (the first, or after a failure)
    "rti": SQPSettings(max_iter=2, tol=1e-3, max_backtracks=8),
}

#: mode -> one line for the command's help (docs/realtime.md says more)
SUMMARIES = {
    "default": "SQP to 1e-4 (at most 10 iterations per level)",
    "realtime": "2 SQP iterations per level on condensed QPs solved by DAQP, the loop compiled in C where it can run",
    "converged": "SQP to 1e-6 (at most 100 iterations per level)",
    "reference": "SQP to 1e-9: the converged answer the other modes are measured against",
    "codegen": "the realtime SQP compiled whole: each level's loop in C with DAQP (CVXPYgen's OSQP with --solver OSQP)",
    "rti": "real-time iteration: each level prepared before the state arrives, one QP at feedback",
}
