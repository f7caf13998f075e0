"""Per-QP solve time of the condensed level QP (DAQP on the dense path, condensing included) against
the sparse level QP on the direct OSQP path (the realtime mode's settings), on the QPs of a closed loop
of the case study.

The QPs are those a realtime closed loop of cart-arm solves (both levels, every SQP iteration), taken
as they are passed to ``qp.set``; each is then solved by both QPs of its level, in the loop's order
(so OSQP is warm-started from the previous QP of its level as in the loop), ``--repeat`` times over;
each QP's time (set + solve, condensing included) is its best over the passes. The script prints the
median and p90 over the QPs and their ratio, for N = 25 and N = 100 (T = 0.5 s), and the condensed QP
with DAQP on the whole QP (without the working set of lexmpc/qp/dense.py, which takes QPs of 100
variables or more).

    python3 scripts/condensed_qp_bench.py [--duration 0.4] [--repeat 5] [--intervals 25 100] [--problem panda]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lexmpc import LexMPC
from lexmpc.problem import load_problem
from lexmpc.qp import dense as dense_path
from lexmpc.qp import resolve


def capture(problem, mpc, duration):
    """(level, lin, rows, rates) of every QP the closed loop sets, in order."""
    caught = []
    for level in mpc.levels:
        original = level.qp.set

        def spy(lin, rows, rates=None, _original=original, _level=level):
            caught.append((_level, lin, rows, rates))
            return _original(lin, rows, rates)

        level.qp.set = spy
    problem.simulate(mpc, duration=duration, progress=False)
    return caught


def solve_all(qps, solver, caught):
    """Set and solve every captured QP in order on its level's QP: (time [s], U or None) of each."""
    out = []
    for level, lin, rows, rates in caught:
        qp = qps[level.p]
        t0 = time.perf_counter()
        qp.set(lin, rows, rates)
        ok = qp.solve(solver).ok
        out.append((time.perf_counter() - t0, qp.solution()[1] if ok else None))
    return out


def bench(intervals, duration, repeat, name="cart-arm"):
    problem = load_problem(name)
    options = dict(input_weight=problem.params["phi"], rate_weight=problem.params.get("rate_weight", 0.0),
                   horizon=0.5, intervals=intervals, mode="realtime")
    mpc = LexMPC(problem.system, problem.hierarchy, condensed=False, **options)
    caught = capture(problem, mpc, duration)
    sparse = {lv.p: lv.make_qp(False) for lv in mpc.levels}
    dense = {lv.p: lv.make_qp(True) for lv in mpc.levels}
    osqp, daqp = resolve("realtime", condensed=False), resolve("realtime")
    solve_all(sparse, osqp, caught[:4])               # the backends built (OSQP set up) before timing
    solve_all(dense, daqp, caught[:4])
    whole = {lv.p: lv.make_qp(True) for lv in mpc.levels}
    t_s, t_d, t_w = (np.full(len(caught), np.inf) for _ in range(3))
    for _ in range(repeat):                           # each pass in the loop's order (OSQP warm as in the loop)
        runs_s, runs_d = solve_all(sparse, osqp, caught), solve_all(dense, daqp, caught)
        saved, dense_path.ROWS_ONLY_FROM = dense_path.ROWS_ONLY_FROM, 10**9     # DAQP on the whole QP
        try:
            runs_w = solve_all(whole, daqp, caught)
        finally:
            dense_path.ROWS_ONLY_FROM = saved
        t_s = np.minimum(t_s, [t for t, _ in runs_s])
        t_d = np.minimum(t_d, [t for t, _ in runs_d])
        t_w = np.minimum(t_w, [t for t, _ in runs_w])
    both = [i for i, ((_, us), (_, ud)) in enumerate(zip(runs_s, runs_d)) if us is not None and ud is not None]
    du = max(float(np.max(np.abs(runs_s[i][1] - runs_d[i][1]))) for i in both)
    dw = max(float(np.max(np.abs(runs_w[i][1] - runs_d[i][1]))) for i in both if runs_w[i][1] is not None)
    t_s, t_d, t_w = t_s[both] * 1e3, t_d[both] * 1e3, t_w[both] * 1e3
    nvar = dense[1].u.size + (0 if dense[1].delta is None else dense[1].delta.size)
    print(f"{name}, N = {intervals}: {len(both)} QPs of {len(caught)} solved by both ({nvar} condensed variables "
          f"at level 1); max |U_osqp - U_daqp| = {du:.1e}; working set against whole QP {dw:.1e}")
    for label, t in (("sparse, direct OSQP", t_s), ("condensed, DAQP dense", t_d),
                     ("condensed, DAQP whole QP", t_w)):
        print(f"  {label:<24} median {np.median(t):7.3f} ms   p90 {np.percentile(t, 90):7.3f} ms")
    print(f"  ratio (sparse / condensed)   median {np.median(t_s) / np.median(t_d):5.2f}   "
          f"p90 {np.percentile(t_s, 90) / np.percentile(t_d, 90):5.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=0.4, help="closed-loop seconds whose QPs are timed")
    ap.add_argument("--repeat", type=int, default=5, help="solves per QP (the best is kept)")
    ap.add_argument("--intervals", type=int, nargs="+", default=[25, 100])
    ap.add_argument("--problem", default="cart-arm", help="the problem whose closed loop gives the QPs")
    args = ap.parse_args()
    for N in args.intervals:
        bench(N, args.duration, args.repeat, args.problem)


if __name__ == "__main__":
    main()
