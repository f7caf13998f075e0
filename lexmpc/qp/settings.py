"""Every QP solver settings table of lexmpc, in one place.

Every QP of lexmpc has a known feasible point (its warm start), so OSQP's infeasibility certificates
are made strict: with its defaults it wrongly reported degenerate but feasible levels as infeasible.
OSQP polishes its solution to an exact active set, so the first-step rows hold to about 1e-7 even
with loose ADMM tolerances (lexmpc/qp/direct_osqp.py re-solves tightly when polishing fails).
The dense path (lexmpc/qp/dense.py, the condensed level QPs) has its own table: DAQP's active set is
exact, its primal tolerance bounds what an inactive row may be violated by; PROXQP stops at eps_abs.
"""

from __future__ import annotations

#: the settings of a solver used without a mode (pointwise CLF-QP, safety filters, the default mode)
DEFAULT_SETTINGS: dict[str, dict] = {
    "OSQP": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000, "polishing": True,
             "eps_prim_inf": 1e-10, "eps_dual_inf": 1e-10},
    "CLARABEL": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
}
#: the MPC's default mode: the default OSQP with more refinement steps after polishing (the three of
#: OSQP's default left the first-step rows at up to 5e-9 relative in some binding-rate-bound steps;
#: ten bring them under 1e-9, tests/test_rates.py)
DEFAULT_MPC_OSQP = {**DEFAULT_SETTINGS["OSQP"], "polish_refine_iter": 10}
#: the realtime mode's OSQP: looser ADMM tolerances, the exact active set recovered by polishing
REALTIME_OSQP = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 20000, "polishing": True,
                 "eps_prim_inf": 1e-10, "eps_dual_inf": 1e-10}
#: the converged mode's OSQP: polishing recovers the exact active-set solution, so the ADMM tolerance
#: only has to be good enough for polishing to succeed (else a tight re-solve follows)
CONVERGED_OSQP = {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 50000, "polishing": True,
                  "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12}
#: tight settings of the reference mode (and of CLARABEL in the converged mode)
REFERENCE_SETTINGS: dict[str, dict] = {
    "OSQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000, "polishing": True,
             "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12},
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
}
#: embedded OSQP (the codegen mode) has no polishing: its tolerance bounds the accuracy of the
#: first-step rows. On the case study's 10 s (lexmpc bench) 1e-7 gave priority rows to 8.5e-10 in one
#: run and to 4.0e-9 in another whose closed loop differed by rounding (compiled code for another
#: instruction set), with one level-2 solve wrongly called infeasible; 1e-8 with strict infeasibility
#: certificates gives 2.3e-10 and none, for about 10 % more time per step
CODEGEN_OSQP = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000, "eps_prim_inf": 1e-10, "eps_dual_inf": 1e-10}
#: the settings of the dense path, whatever the mode (DAQP and PROXQP on the cvxpy path keep their
#: defaults): DAQP's primal tolerance tight (its default is 1e-6), so every row holds to 1e-10; PROXQP
#: at 1e-12 (at 1e-10 its inputs differed from DAQP's by 2.6e-7 on the case study with joint limits),
#: its infeasibility certificates strict (with its defaults it called a third of those feasible QPs
#: infeasible)
DENSE_SETTINGS: dict[str, dict] = {
    "DAQP": {"primal_tol": 1e-10},
    "PROXQP": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 10000, "eps_primal_inf": 1e-12,
               "eps_dual_inf": 1e-12},
}
