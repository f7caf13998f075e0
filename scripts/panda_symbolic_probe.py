"""How large the Panda's compiled horizon would be: the symbolic forward dynamics (RNEA-based M and
bias, lexmpc/model/pinocchio_symbolic.py, a solve of M ddq = u - bias), one RK4 interval and its
Jacobian, as CasADi instructions, size of the generated C, gcc -O2 time and time per call. The MX form
calls the forward dynamics and its forward derivative as functions (not inlined); ``--sx`` also
builds the fully inlined SX Jacobian (about 10 minutes of gcc on a 2-core machine).

    python scripts/panda_symbolic_probe.py [--sx]
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from lexmpc import load_problem


def compile_and_time(fun: ca.Function, folder: Path, args: list) -> tuple[int, float, float]:
    """(bytes of C, seconds of gcc, microseconds per call)."""
    name = fun.name()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fun)
    cg.generate(str(folder) + "/")
    t0 = time.perf_counter()
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", str(folder / f"{name}.c"), "-o", str(folder / f"{name}.so")],
                   check=True)
    seconds = time.perf_counter() - t0
    lib = ca.external(name, str(folder / f"{name}.so"))
    t0 = time.perf_counter()
    for _ in range(200):
        lib(*args)
    return (folder / f"{name}.c").stat().st_size, seconds, (time.perf_counter() - t0) / 200 * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sx", action="store_true", help="also the inlined SX Jacobian (slow to compile)")
    args = ap.parse_args()
    robot = load_problem("panda", {"duration": 0.1}).system.symbolic()
    n, h = robot.n, 0.02
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
    xdot = ca.Function("xdot", [x, u], [robot.xdot(x, u)])
    print(f"forward dynamics: {xdot.n_instructions()} instructions")
    rng = np.random.default_rng(0)
    xv, uv = 0.3 * rng.standard_normal(2 * n), rng.standard_normal(n)
    folder = Path(tempfile.mkdtemp())

    def rk4(f, xk, uk):
        k1 = f(xk, uk)
        k2 = f(xk + h / 2 * k1, uk)
        k3 = f(xk + h / 2 * k2, uk)
        k4 = f(xk + h * k3, uk)
        return xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    xm, um = ca.MX.sym("x", 2 * n), ca.MX.sym("u", n)
    phi = rk4(xdot, xm, um)
    mx = ca.Function("panda_mx_jac", [xm, um], [phi, ca.jacobian(phi, ca.vertcat(xm, um))])
    inner = sum(mx.get_function(k).n_instructions() for k in mx.get_function())
    size, seconds, us = compile_and_time(mx, folder, [xv, uv])
    print(f"MX interval and Jacobian: {mx.n_instructions()} + {inner} instructions in the functions it calls; "
          f"C {size / 1e6:.1f} MB, gcc {seconds:.0f} s, {us:.0f} us per call (25 per horizon)")
    if args.sx:
        phi_sx = rk4(lambda a, b: robot.xdot(a, b), x, u)
        sx = ca.Function("panda_sx_jac", [x, u], [phi_sx, ca.jacobian(phi_sx, ca.vertcat(x, u))])
        size, seconds, us = compile_and_time(sx, folder, [xv, uv])
        print(f"SX interval and Jacobian: {sx.n_instructions()} instructions; C {size / 1e6:.1f} MB, gcc "
              f"{seconds:.0f} s, {us:.0f} us per call")


if __name__ == "__main__":
    main()
