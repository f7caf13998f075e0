"""Record the closed loops that tests/test_recorded_closed_loops.py compares against.

    python scripts/record_closed_loops.py                       # with the code of this checkout
    python scripts/record_closed_loops.py --before-rates        # with a checkout older than the rate term

The recording holds x and u at every control step of each case, and the versions of the numerical
libraries and the BLAS kernel it was made with (a new numpy, OSQP, CLARABEL or Pinocchio, or another
OpenBLAS kernel, changes the last digits, and a chaotic closed loop then parts ways). To keep the
recording a statement about older code, run this file from the current tree with the older checkout
installed, e.g. (commit 282d870, the last before the input-rate term; its closed loops equal those of
eadbe4e, before the regrouping, as CI checked):

    git worktree add /tmp/before 282d870
    python -m venv --system-site-packages /tmp/venv && /tmp/venv/bin/pip install --no-deps -e /tmp/before
    /tmp/venv/bin/python scripts/record_closed_loops.py --before-rates --commit 282d870
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "closed_loops.npz"
#: the libraries whose versions decide the last digits of a closed loop
LIBRARIES = ("numpy", "scipy", "cvxpy", "osqp", "clarabel", "pin")


def versions() -> dict[str, str]:
    """The installed versions of :data:`LIBRARIES` ("-" for a missing one)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in LIBRARIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "-"
    return out


def test_module() -> Any:
    """tests/test_recorded_closed_loops.py, read from the file (not imported as a test)."""
    spec = importlib.util.spec_from_file_location("recorded", ROOT / "tests" / "test_recorded_closed_loops.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["recorded"] = module
    spec.loader.exec_module(module)
    return module


def cases() -> tuple[dict, list[str]]:
    """The test module's CASES and its paper overrides."""
    module = test_module()
    return module.CASES, module.PAPER


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before-rates", action="store_true",
                    help="the installed code has no rate_weight / pointwise_reference keys: do not set them")
    ap.add_argument("--commit", default="", help="the commit of the installed code, stored with the recording")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    import lexmpc as lm

    table, paper = cases()
    data: dict[str, np.ndarray] = {}
    for case, (name, overrides, controller, options, duration) in table.items():
        try:
            problem = lm.load_problem(name, overrides + ([] if args.before_rates else paper))
        except lm.MissingExtraError as exc:
            print(f"{case}: skipped ({exc})", file=sys.stderr)
            continue
        if args.before_rates:           # code before issue 12 knows no condensed / compiled options
            options = {k: v for k, v in options.items() if k not in ("condensed", "compiled")}
        log = problem.simulate(problem.controller(controller, **options), duration=duration, progress=False)
        if log.fallbacks:
            raise SystemExit(f"{case}: {log.fallbacks} fallbacks; a recording must have none")
        data[f"{case}/x"], data[f"{case}/u"] = log.x, log.u
        print(f"{case}: {len(log.t)} steps", file=sys.stderr)
    meta = {**versions(), "blas": test_module().blas_kernel(), "commit": args.commit or "working tree"}
    data["versions"] = np.array([f"{k}={v}" for k, v in meta.items()])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **data)
    print(f"wrote {args.out} ({', '.join(f'{k} {v}' for k, v in meta.items())})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
