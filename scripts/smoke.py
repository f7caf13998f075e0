"""A smoke test of every controller and MPC mode: a short closed loop each, no fallback, finite inputs.

    python scripts/smoke.py

.ci/check_floors runs it against the oldest versions of the dependencies that pyproject.toml allows.
"""

from __future__ import annotations

import sys

import numpy as np

import lexmpc as lm

RUNS = [("nominal", {}), ("pd", {}), ("pointwise", {}), ("pointwise", {"solver": "CLARABEL"}),
        ("mpc", {"mode": "default"}), ("mpc", {"mode": "realtime"}), ("mpc", {"mode": "realtime", "condensed": False}),
        ("mpc", {"mode": "converged"}), ("mpc", {"mode": "reference"})]


def main() -> int:
    bad = 0
    for name, options in RUNS:
        for overrides in ([], ["u_max=8"]):
            problem = lm.load_problem("cart-arm", overrides)
            ctrl = problem.controller(name, **options)
            log = problem.simulate(ctrl, duration=0.2, progress="none")
            # the fast paths must be there too: a realtime mode that fell back to CVXPY is not real time
            paths = getattr(getattr(ctrl, "solver", None), "fallbacks", [])
            ok = (len(log.t) == 10 and log.fallbacks == 0 and not log.diverged and np.all(np.isfinite(log.u))
                  and np.all(np.abs(log.u) <= problem.system.u_max) and not paths)
            bad += not ok
            print(f"{'ok  ' if ok else 'FAIL'} {name} {options} {overrides}: steps {len(log.t)}, "
                  f"fallbacks {log.fallbacks}, statuses {sorted({s.value for st in log.status for s in st})}")
    print("smoke test:", "passed" if not bad else f"{bad} failed")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
