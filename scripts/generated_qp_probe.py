"""Would a QP solver generated with the model numerics beat DAQP? The level QPs of a realtime closed
loop of the case study (its condensed dense form, as DAQP receives them), solved by CasADi's
active-set solver QRQP, in CasADi's virtual machine and as generated C (the route that puts the QP
into the same generated library as the model numerics), against DAQP on the same data: time per
solve and the largest relative difference of the solutions.

    python scripts/generated_qp_probe.py [--duration 1.0]
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import daqp
import numpy as np

from lexmpc import load_problem
from lexmpc.qp import dense


def capture(duration: float) -> list[tuple]:
    """The dense QPs of level 1 (one shape) over a realtime closed loop."""
    caught = []
    original = dense.DenseBackend._daqp

    def spy(self):
        p = self.problem
        caught.append((p.H.copy(), p.q.copy(), p.C.copy(), p.lower.copy(), p.upper.copy(), p.nb))
        return original(self)

    dense.DenseBackend._daqp = spy
    try:
        problem = load_problem("cart-arm", {"duration": duration})
        problem.simulate(problem.controller("mpc", mode="realtime"), progress=False)
    finally:
        dense.DenseBackend._daqp = original
    return [c for c in caught if c[2].shape == caught[0][2].shape]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0)
    args = ap.parse_args()
    qps = capture(args.duration)
    n, m = qps[0][0].shape[0], qps[0][2].shape[0]
    solver = ca.conic("S", "qrqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)},
                      {"print_iter": False, "print_header": False, "print_info": False, "max_iter": 1000})
    sym = [ca.MX.sym(k, *shape) for k, shape in (("h", (n, n)), ("g", (n, 1)), ("a", (m, n)), ("lba", (m, 1)),
                                                   ("uba", (m, 1)), ("lbx", (n, 1)), ("ubx", (n, 1)))]
    res = solver(h=sym[0], g=sym[1], a=sym[2], lba=sym[3], uba=sym[4], lbx=sym[5], ubx=sym[6])
    fun = ca.Function("qp_probe", sym, [res["x"]])
    folder = Path(tempfile.mkdtemp())
    cg = ca.CodeGenerator("qp_probe.c", {"with_header": False})
    cg.add(fun)
    cg.generate(str(folder) + "/")
    t0 = time.perf_counter()
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", str(folder / "qp_probe.c"), "-o", str(folder / "qp_probe.so"),
                    "-lm"], check=True)
    print(f"{len(qps)} QPs of {n} variables and {m} rows; generated C compiled in {time.perf_counter() - t0:.1f} s")
    generated = ca.external("qp_probe", str(folder / "qp_probe.so"))
    for name, f in (("QRQP, virtual machine", fun), ("QRQP, generated C", generated)):
        times, errors, times_daqp = [], [], []
        for H, q, C, lo, up, nb in qps:
            lbx, ubx = np.full(n, -np.inf), np.full(n, np.inf)
            lbx[:nb], ubx[:nb] = lo[:nb], up[:nb]
            t0 = time.perf_counter()
            x = np.asarray(f(H, q, C, lo[nb:], up[nb:], lbx, ubx)).ravel()
            times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            x_daqp = daqp.solve(H, q, C, up, lo)[0]
            times_daqp.append(time.perf_counter() - t0)
            errors.append(float(np.max(np.abs(x - x_daqp)) / (1.0 + np.max(np.abs(x_daqp)))))
        print(f"{name}: median {1e6 * np.median(times):.0f} us per QP (DAQP {1e6 * np.median(times_daqp):.0f} us, "
              f"{np.median(times) / np.median(times_daqp):.1f}x); largest relative difference from DAQP "
              f"{max(errors):.1e}")


if __name__ == "__main__":
    main()
