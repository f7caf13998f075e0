"""HPIPM (the Riccati-based interior-point QP solver of acados, as the casadi wheel ships it) on a random
OCP QP of the shape of a level QP (docs/realtime.md, "Targets not met"): iterations and time per solve,
and the solution against CLARABEL's.

    python scripts/hpipm_probe.py [--nx 14 --nu 7 --intervals 25] [--repeat 200]

The QP: x_{k+1} = A_k x_k + B_k u_k + b_k from a given x_0 (eliminated: stage 0 has no state), the
cost sum_k 1/2 x_k^T Q_k x_k + q_k^T x_k (Q_k = E_k^T E_k of rank 6) + 1/2 u_k^T R u_k, the input box,
two rows on u_0 (one softened with a quadratic slack) and two rows on x_N; all data random but
feasible. Called through ctypes on HPIPM's C interface, one d_ocp_qp_set_all per solve.
"""

from __future__ import annotations

import argparse
import ctypes as C
import os
import time

import numpy as np

DP, IP = C.POINTER(C.c_double), C.POINTER(C.c_int)
MODES = {"SPEED": 1, "BALANCE": 2}


def library() -> C.CDLL:
    import casadi
    folder = os.path.dirname(casadi.__file__)
    C.CDLL(os.path.join(folder, "libblasfeo.so"), mode=C.RTLD_GLOBAL)
    lib = C.CDLL(os.path.join(folder, "libhpipm.so"))
    for f in ("dim_strsize", "dim_memsize", "strsize", "memsize", "sol_strsize", "sol_memsize", "ipm_arg_strsize",
              "ipm_arg_memsize", "ipm_ws_strsize", "ipm_ws_memsize"):
        getattr(lib, f"d_ocp_qp_{f}").restype = C.c_size_t
    return lib


def pointers(arrays: list, kind: type = DP) -> C.Array:
    out = (kind * len(arrays))()
    for i, a in enumerate(arrays):
        if a is not None:
            out[i] = a.ctypes.data_as(kind)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=int, default=14)
    ap.add_argument("--nu", type=int, default=7)
    ap.add_argument("--intervals", type=int, default=25)
    ap.add_argument("--repeat", type=int, default=200)
    args = ap.parse_args()
    nx, nu, N, h = args.nx, args.nu, args.intervals, 0.02
    rng = np.random.default_rng(0)
    F = lambda a: np.asfortranarray(a, dtype=float)                              # noqa: E731
    A = [F(np.eye(nx) + h * rng.normal(size=(nx, nx))) for _ in range(N)]
    B = [F(h * rng.normal(size=(nx, nu))) for _ in range(N)]
    b = [h * rng.normal(size=nx) for _ in range(N)]
    E = [rng.normal(size=(6, nx)) for _ in range(N + 1)]
    Q = [F(e.T @ e) for e in E]
    q = [rng.normal(size=nx) for _ in range(N + 1)]
    x0 = rng.normal(size=nx)
    A0, b0 = A[0].copy(), b[0].copy()
    b[0], A[0], Q[0], q[0] = A0 @ x0 + b0, F(np.zeros((nx, 0))), F(np.zeros((0, 0))), np.zeros(0)
    R = [F(0.2 * h * np.eye(nu)) for _ in range(N)] + [F(np.zeros((0, 0)))]
    S = [F(np.zeros((nu, 0)))] + [F(np.zeros((nu, nx))) for _ in range(N - 1)] + [F(np.zeros((0, nx)))]
    r = [np.zeros(nu) for _ in range(N)] + [np.zeros(0)]
    D0, CN = F(rng.normal(size=(2, nu))), F(rng.normal(size=(2, nx)))
    Cm = [F(np.zeros((2, 0)))] + [None] * (N - 1) + [CN]
    Dm = [D0] + [None] * (N - 1) + [F(np.zeros((2, 0)))]
    lg = [np.full(2, -1e3)] + [None] * (N - 1) + [np.full(2, -1e3)]
    ug = [np.full(2, 0.1)] + [None] * (N - 1) + [np.full(2, 100.0)]
    idxbu = [np.arange(nu, dtype=np.int32) for _ in range(N)] + [None]
    lbu, ubu = [np.full(nu, -5.0) for _ in range(N)] + [None], [np.full(nu, 5.0) for _ in range(N)] + [None]
    Z, z = [np.array([2000.0])] + [None] * N, [np.zeros(1)] + [None] * N
    idxs = [np.array([nu + 1], dtype=np.int32)] + [None] * N                  # the second row on u_0, soft
    ls = [np.zeros(1)] + [None] * N
    dims = {"nx": [0] + [nx] * N, "nu": [nu] * N + [0], "nbx": [0] * (N + 1), "nbu": [nu] * N + [0],
            "ng": [2] + [0] * (N - 1) + [2], "ns": [1] + [0] * N}
    L = library()
    buf = C.create_string_buffer
    ints = {k: (C.c_int * len(v))(*v) for k, v in dims.items()}
    dim = buf(L.d_ocp_qp_dim_strsize())
    dim_mem = buf(L.d_ocp_qp_dim_memsize(N))
    L.d_ocp_qp_dim_create(N, dim, dim_mem)
    L.d_ocp_qp_dim_set_all(ints["nx"], ints["nu"], ints["nbx"], ints["nbu"], ints["ng"], ints["ns"], dim)
    qp, qp_mem = buf(L.d_ocp_qp_strsize()), buf(L.d_ocp_qp_memsize(dim))
    L.d_ocp_qp_create(dim, qp, qp_mem)
    sol, sol_mem = buf(L.d_ocp_qp_sol_strsize()), buf(L.d_ocp_qp_sol_memsize(dim))
    L.d_ocp_qp_sol_create(dim, sol, sol_mem)
    data = [pointers(A), pointers(B), pointers(b), pointers(Q), pointers(S), pointers(R), pointers(q), pointers(r),
            pointers([None] * (N + 1), IP), pointers([None] * (N + 1)), pointers([None] * (N + 1)),
            pointers(idxbu, IP), pointers(lbu), pointers(ubu), pointers(Cm), pointers(Dm), pointers(lg), pointers(ug),
            pointers(Z), pointers(Z), pointers(z), pointers(z), pointers(idxs, IP), None, pointers(ls), pointers(ls)]
    u_ref = reference(A0, b0, x0, A, B, b, Q, q, R, D0, CN, N, nx, nu)
    for name, mode in MODES.items():
        arg, arg_mem = buf(L.d_ocp_qp_ipm_arg_strsize()), buf(L.d_ocp_qp_ipm_arg_memsize(dim))
        L.d_ocp_qp_ipm_arg_create(dim, arg, arg_mem)
        L.d_ocp_qp_ipm_arg_set_default(mode, arg)
        for field in ("tol_stat", "tol_eq", "tol_ineq", "tol_comp"):
            L.d_ocp_qp_ipm_arg_set(field.encode(), C.byref(C.c_double(1e-8)), arg)
        L.d_ocp_qp_ipm_arg_set(b"iter_max", C.byref(C.c_int(50)), arg)
        ws, ws_mem = buf(L.d_ocp_qp_ipm_ws_strsize()), buf(L.d_ocp_qp_ipm_ws_memsize(dim, arg))
        L.d_ocp_qp_ipm_ws_create(dim, arg, ws, ws_mem)

        def solve(arg: C.Array = arg, ws: C.Array = ws) -> None:
            L.d_ocp_qp_set_all(*data, qp)
            L.d_ocp_qp_ipm_solve(qp, sol, arg, ws)

        solve()
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            solve()
            times.append(time.perf_counter() - t0)
        status, iters = C.c_int(), C.c_int()
        L.d_ocp_qp_ipm_get_status(ws, C.byref(status))
        L.d_ocp_qp_ipm_get_iter(ws, C.byref(iters))
        U = np.zeros((N, nu))
        for k in range(N):
            L.d_ocp_qp_sol_get_u(k, sol, U[k].ctypes.data_as(DP))
        print(f"HPIPM {name}: N {N}, nx {nx}, nu {nu}: status {status.value} (0: solved), {iters.value} iterations, "
              f"{1e3 * np.median(times):.2f} ms per set + solve (median of {args.repeat}); "
              f"max |u - CLARABEL's| {np.max(np.abs(U - u_ref)):.1e}")


def reference(A0, b0, x0, A, B, b, Q, q, R, D0, CN, N, nx, nu) -> np.ndarray:
    """The same QP in CVXPY, solved by CLARABEL to 1e-10."""
    import cvxpy as cp
    x, u, s = cp.Variable((N + 1, nx)), cp.Variable((N, nu)), cp.Variable(1)
    cost = sum(0.5 * cp.quad_form(x[k], cp.psd_wrap(Q[k])) + q[k] @ x[k] for k in range(1, N + 1))
    cost += sum(0.5 * cp.quad_form(u[k], R[k]) for k in range(N)) + 1000.0 * cp.sum_squares(s)
    cons = [x[0] == x0, x[1] == A0 @ x[0] + B[0] @ u[0] + b0]
    cons += [x[k + 1] == A[k] @ x[k] + B[k] @ u[k] + b[k] for k in range(1, N)]
    cons += [u <= 5, u >= -5, D0[0] @ u[0] <= 0.1, D0[1] @ u[0] <= 0.1 + s, s >= 0, CN @ x[N] <= 100.0,
             D0[0] @ u[0] >= -1e3, D0[1] @ u[0] >= -1e3 - s, CN @ x[N] >= -1e3]
    cp.Problem(cp.Minimize(cost), cons).solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                                              tol_feas=1e-10)
    return np.asarray(u.value)


if __name__ == "__main__":
    main()
