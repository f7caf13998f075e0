"""Would a QP solver generated with the model numerics beat DAQP? The level QPs of a realtime closed
loop of the case study (its condensed dense form, as DAQP receives them), solved by CasADi's QP
interfaces, QRQP (its own active-set solver) and DAQP (linked from the library the casadi wheel
ships), each in CasADi's virtual machine and as generated C (the route that puts the QP into the
same generated library as the model numerics), against DAQP's Python binding on the same data: time
per solve (a plain CasADi call, its conversions included) and the largest relative difference of
the solutions.

    python scripts/generated_qp_probe.py [--duration 1.0] [--plugins qrqp,daqp]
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
        # the Python SQP loop, whose DAQP calls the spy sees
        problem.simulate(problem.controller("mpc", mode="realtime", compiled_sqp=False), progress=False)
    finally:
        dense.DenseBackend._daqp = original
    return [c for c in caught if c[2].shape == caught[0][2].shape]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--plugins", default="qrqp,daqp", help="CasADi QP interfaces to generate")
    args = ap.parse_args()
    qps = capture(args.duration)
    n, m = qps[0][0].shape[0], qps[0][2].shape[0]
    print(f"{len(qps)} QPs of {n} variables and {m} rows")
    for plugin in args.plugins.split(","):
        fun, generated = build(plugin, n, m)
        for name, f in ((f"{plugin.upper()}, virtual machine", fun), (f"{plugin.upper()}, generated C", generated)):
            report(name, f, qps, n)


def build(plugin: str, n: int, m: int) -> tuple:
    """The conic of ``plugin`` as a CasADi function, and the same function generated as C and compiled."""
    options = {"print_iter": False, "print_header": False, "print_info": False, "max_iter": 1000} \
        if plugin == "qrqp" else {}
    solver = ca.conic("S", plugin, {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)}, options)
    sym = [ca.MX.sym(k, *shape) for k, shape in (("h", (n, n)), ("g", (n, 1)), ("a", (m, n)), ("lba", (m, 1)),
                                                   ("uba", (m, 1)), ("lbx", (n, 1)), ("ubx", (n, 1)))]
    res = solver(h=sym[0], g=sym[1], a=sym[2], lba=sym[3], uba=sym[4], lbx=sym[5], ubx=sym[6])
    fun = ca.Function(f"qp_{plugin}", sym, [res["x"]])
    folder = Path(tempfile.mkdtemp())
    cg = ca.CodeGenerator(f"qp_{plugin}.c", {"with_header": False})
    cg.add(fun)
    cg.generate(str(folder) + "/")
    casadi_dir = Path(ca.__file__).parent
    extra = [f"-I{casadi_dir / 'include'}", str(casadi_dir / "libdaqpstat.a")] if plugin == "daqp" else []
    t0 = time.perf_counter()
    lib = folder / f"qp_{plugin}.so"
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", str(folder / f"qp_{plugin}.c"), *extra, "-o", str(lib), "-lm"],
                   check=True)
    print(f"{plugin}: generated C compiled in {time.perf_counter() - t0:.1f} s")
    return fun, ca.external(f"qp_{plugin}", str(lib))


def report(name: str, f, qps: list[tuple], n: int) -> None:
    """Time per QP and the largest relative difference from DAQP's Python binding."""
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
