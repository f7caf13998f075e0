"""Closed loops against trajectories recorded with older code: the same states and inputs to 1e-12, for
every controller and MPC mode on the case study, and for joint limits, a moving reference, a URDF
robot and the Panda.

The recording (tests/data/closed_loops.npz, made by scripts/record_closed_loops.py) holds x and u at
every control step, made with commit 282d870, the last before the input-rate term (its closed loops
equal those of eadbe4e, before the package was regrouped into layers). Runs are deterministic (the
same command twice gives the same numbers bit for bit). Every run sets the paper's formulation (no
input-rate term, the pointwise CLF-QP's u_ref = 0), whatever the problem's defaults: ``rate_weight=0``
must give the closed loops of before the rate term existed.

The last digits depend on the numerical libraries and on the kernels OpenBLAS picks for the CPU
(Haswell's AVX2 and SkylakeX's AVX-512 round differently): where the installed numpy, scipy, CVXPY,
OSQP, CLARABEL or Pinocchio, or the BLAS kernel, differ from the recording's, the first :data:`EARLY`
steps are compared at 1e-6 instead (a chaotic closed loop parts ways later) and the test says so
(``OPENBLAS_CORETYPE=Haswell`` selects the recording's kernel on a newer CPU).
"""

import warnings
from pathlib import Path

import numpy as np
import pytest

import lexmpc as lm
from lexmpc.qp.settings import DEFAULT_SETTINGS

RECORDED = np.load(Path(__file__).parent / "data" / "closed_loops.npz")
#: the libraries the recording was made with, and its commit
MADE_WITH = dict(item.split("=", 1) for item in RECORDED["versions"])
#: steps compared when the libraries differ from the recording's
EARLY = 10
LIMITS = ["q_min=[-inf, pi/6-0.05, -inf]"]
PAPER = ["rate_weight=0", "pointwise_reference=zero"]
#: the MPC as it was recorded: numpy model numerics (the compiled ones, the default since issue 12,
#: give the same numbers to rounding, which the reference mode's 1e-10 solves carry into the last
#: digits: tests/test_compiled.py compares the two paths); the default, realtime and converged modes
#: with the sparse level QP on OSQP (their default since issue 12, the condensed QP on DAQP, is checked
#: against the sparse QP in tests/test_condensed_qp.py)
NUMPY = {"compiled": False}
RECORDED_REALTIME = {"mode": "realtime", "condensed": False, **NUMPY}
#: the pointwise CLF-QP as it was recorded: OSQP through CVXPY (its default since issue 12, DAQP on the
#: dense path, gives the same inputs to 1.1e-12 over these 10 s; tests/test_pointwise.py compares the two)
RECORDED_POINTWISE = {"solver": "OSQP"}

#: name: (problem, overrides, controller, options, duration [s])
CASES = {
    "cart-arm/pd": ("cart-arm", [], "pd", {}, 20.0),
    "cart-arm/nominal": ("cart-arm", [], "nominal", {}, 20.0),
    "cart-arm/pointwise": ("cart-arm", [], "pointwise", RECORDED_POINTWISE, 10.0),
    # the default mode's OSQP settings as recorded (more refinement after polishing since issue 12)
    "cart-arm/mpc-default": ("cart-arm", [], "mpc", {**NUMPY, "condensed": False, "settings": DEFAULT_SETTINGS["OSQP"]},
                             1.0),
    "cart-arm/mpc-realtime": ("cart-arm", [], "mpc", RECORDED_REALTIME, 1.0),
    "cart-arm/mpc-converged": ("cart-arm", [], "mpc", {"mode": "converged", "condensed": False, **NUMPY}, 0.4),
    "cart-arm/mpc-reference": ("cart-arm", [], "mpc", {"mode": "reference", **NUMPY}, 0.4),
    "cart-arm-limits/nominal": ("cart-arm", LIMITS, "nominal", {}, 3.0),
    "cart-arm-limits/pointwise": ("cart-arm", LIMITS, "pointwise", RECORDED_POINTWISE, 3.0),
    "point-mass-limits/mpc-realtime": ("point-mass", ["q_max=[0.5, inf]"], "mpc", RECORDED_REALTIME, 2.0),
    "planar-circle/nominal": ("planar-circle", [], "nominal", {}, 4.0),
    "cart-arm-urdf/mpc-realtime": ("cart-arm-urdf", [], "mpc", RECORDED_REALTIME, 0.4),
    "panda/nominal": ("panda", [], "nominal", {}, 1.0),
}
#: cases compared at a looser tolerance than 1e-12 on the recording's libraries, and why: the safety
#: filter now solves its hard projection exactly (DAQP; lexmpc/limits/safety_filter.py), where the
#: recording's solved the slack QP to OSQP's tolerance (2.8e-8 from the exact projection on this loop's
#: filtered states, which tests/test_barriers.py checks the filter against)
TOLERANCE = {"cart-arm-limits/nominal": 1e-6}
SLOW = {"cart-arm/mpc-default", "cart-arm/mpc-reference", "point-mass-limits/mpc-realtime"}


def _needs(problem: str) -> None:
    if problem in ("cart-arm-urdf", "panda"):
        pytest.importorskip("pinocchio", reason="the extra 'pin' is not installed")
    if problem == "panda":
        from lexmpc.problems.panda import panda_urdf
        try:
            panda_urdf()
        except lm.MissingExtraError as exc:
            pytest.skip(str(exc))


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW else c for c in CASES])
def test_closed_loop_equals_the_recording(case):
    name, overrides, controller, options, duration = CASES[case]
    _needs(name)
    problem = lm.load_problem(name, overrides + PAPER)
    log = problem.simulate(problem.controller(controller, **options), duration=duration, progress=False)
    x, u = RECORDED[case + "/x"], RECORDED[case + "/u"]
    assert log.x.shape == x.shape and log.fallbacks == 0
    if _same_libraries():
        tol = TOLERANCE.get(case, 1e-12)
        assert np.max(np.abs(log.x - x)) <= tol
        assert np.max(np.abs(log.u - u)) <= tol
    else:
        assert np.max(np.abs(log.x[:EARLY] - x[:EARLY])) <= 1e-6
        assert np.max(np.abs(log.u[:EARLY] - u[:EARLY])) <= 1e-6
        warnings.warn(f"compared the first {EARLY} steps at 1e-6 only: the recording was made with "
                      f"{MADE_WITH}; re-record with scripts/record_closed_loops.py", stacklevel=1)


def blas_kernel() -> str:
    """The kernel family numpy's OpenBLAS runs on this CPU (e.g. "Haswell", "SkylakeX"; "-" unknown)."""
    import ctypes

    for lib in Path(np.__file__).parent.parent.joinpath("numpy.libs").glob("*openblas*"):
        for symbol in ("scipy_openblas_get_corename64_", "openblas_get_corename64_", "openblas_get_corename"):
            get = getattr(ctypes.CDLL(str(lib)), symbol, None)
            if get is not None:
                get.restype = ctypes.c_char_p
                return get().decode()
    return "-"


def _same_libraries() -> bool:
    """Whether the installed numerical libraries, and the BLAS kernel, are those of the recording."""
    from importlib.metadata import PackageNotFoundError, version

    if MADE_WITH.get("blas", "-") != blas_kernel():
        return False
    for name, made in MADE_WITH.items():
        if name in ("commit", "blas"):
            continue
        try:
            installed = version(name)
        except PackageNotFoundError:
            installed = "-"
        if installed != made:
            return False
    return True
