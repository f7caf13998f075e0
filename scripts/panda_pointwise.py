"""Why the pointwise CLF-QP loses the Panda (docs/robots.md): three measured runs of 5 s.

    python scripts/panda_pointwise.py

1. the default scenario: the largest residual of the level-1 CLF row LfV + LgV u + sigma <= 0 at
   the applied inputs (the rows hold at every sampling instant) and the hand-position error;
2. the hand-position task alone (one level, so no lower level acts): its error still grows;
3. the default scenario with a 2 ms control period.
"""
from __future__ import annotations

import copy

import numpy as np

from lexmpc import Hierarchy, Problem, load_problem


def position_error(log):
    return np.linalg.norm(log.y["position"] - log.yd["position"], axis=1)


def only_levels(problem, levels) -> Problem:
    """``problem`` with the hierarchy cut to ``levels`` (and their set-points)."""
    sc = copy.copy(problem.scenario)
    names = {t.name for lv in levels for t in lv}
    sc.setpoints = {k: v for k, v in problem.scenario.setpoints.items() if k in names}
    return Problem(problem.name, problem.system, Hierarchy(levels), sc, problem.params, barriers=problem.barriers)


def report(label: str, log) -> None:
    e = position_error(log)
    residual = max((r.levels[0].hard_residual for r in log.results if r.levels), default=-np.inf)
    print(f"{label:42s} position error {e[0]:.3f} -> max {e.max():.3f}, final {e[-1]:.3f} m; "
          f"largest level-1 row residual {residual:.1e}; fallbacks {log.fallbacks}", flush=True)


def main() -> int:
    panda = load_problem("panda")
    report("default scenario (3 levels, dt = 20 ms)", panda.simulate(panda.controller("pointwise"), progress=False))
    alone = only_levels(panda, [panda.hierarchy.levels[0]])
    report("hand position alone (1 level)", alone.simulate(alone.controller("pointwise"), progress=False))
    fast = load_problem("panda", {"dt": 0.002, "substeps": 2})
    report("default scenario, dt = 2 ms", fast.simulate(fast.controller("pointwise"), progress=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
