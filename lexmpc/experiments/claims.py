"""The paper's three claims about its case study, measured on runs (never assumed).

(a) the MPC converges faster than the nominal law for tasks 1 and 2, with only a small overshoot on
    task 2;
(b) its inputs show small spikes at set-point changes, but from t = 25 s they are similar to or
    smaller than the nominal law's;
(c) it converges slightly faster than PD, with a larger spike at t = 0 and smaller spikes at the
    later set-point changes.

How each is measured (thresholds are ours, stated here and in the output):
- "converges faster": the mean time to halve a step's error, over the steps where both runs halve
  it, is smaller for the MPC, for each task named;
- "small overshoot": the largest overshoot of task 2 past its set-point, along the step's initial
  error direction, is at most OVERSHOOT_SMALL of the step size, for every step;
- "similar to or smaller" inputs from t = 25 s: the RMS of |u| over t >= 25 s is at most
  SIMILAR_RATIO times the nominal law's;
- "spike" at a set-point change at t_s: the peak of |u| over [t_s, t_s + SPIKE_WINDOW).
"""

from __future__ import annotations

from typing import Any

import numpy as np

OVERSHOOT_SMALL = 0.2
SIMILAR_RATIO = 1.1
SPIKE_WINDOW = 0.5
LATE_FROM = 25.0


def _windows(run, task):
    """Step windows [t_s, t_e) from the set-point changes of ``task``."""
    yd = run.yd[task]
    change = np.nonzero(np.any(np.abs(np.diff(yd, axis=0)) > 0, axis=1))[0] + 1
    starts = [0] + change.tolist()
    ends = change.tolist() + [len(run.t)]
    return list(zip(starts, ends))


def halving_times(run: Any, task: str) -> list[float | None]:
    """Per set-point step of ``task``: the time until its error first halves (None if it never does)."""
    out: list[float | None] = []
    for a, b in _windows(run, task):
        err = np.linalg.norm(run.y[task][a:b] - run.yd[task][a:b], axis=1)
        if err[0] < 1e-9:
            out.append(None)
            continue
        hit = np.nonzero(err <= 0.5 * err[0])[0]
        out.append(float(run.t[a + hit[0]] - run.t[a]) if hit.size else None)
    return out


def overshoots(run, task) -> list:
    """Per step: the largest excursion past the set-point along the initial error, relative to it."""
    out = []
    for a, b in _windows(run, task):
        e = run.y[task][a:b] - run.yd[task][a:b]
        e0 = e[0]
        n2 = float(e0 @ e0)
        out.append(None if n2 < 1e-18 else float(max(0.0, -np.min(e @ e0) / n2)))
    return out


def spikes(run: Any, times: list[float]) -> list[float]:
    """The peak of |u| over [t_s, t_s + SPIKE_WINDOW) after each time t_s."""
    norm_u = np.linalg.norm(run.u, axis=1)
    return [float(np.max(norm_u[(run.t >= ts) & (run.t < ts + SPIKE_WINDOW)], initial=0.0)) for ts in times]


def _faster(a, b, task) -> tuple[bool, str]:
    """Is run ``a`` faster than ``b`` on ``task``, and the figures that say so."""
    ha, hb = halving_times(a, task), halving_times(b, task)
    both = [(x, y) for x, y in zip(ha, hb) if x is not None and y is not None]
    na, nb = sum(x is not None for x in ha), sum(y is not None for y in hb)
    if not both:
        # one of them never halves: the one that halves more steps is faster
        return na > nb, f"{task}: halved {na}/{len(ha)} steps against {nb}/{len(hb)}"
    ma, mb = float(np.mean([x for x, _ in both])), float(np.mean([y for _, y in both]))
    return ma < mb and na >= nb, (f"{task}: mean time to halve {ma:.2f} s against {mb:.2f} s "
                                  f"(halved {na}/{len(ha)} against {nb}/{len(hb)} steps)")


def _verdict(parts: list[tuple[bool | None, str]]) -> bool:
    """All measured parts hold (parts with ok = None are information only)."""
    return all(ok for ok, _ in parts if ok is not None)


def _spikes_text(values: list[float]) -> str:
    return ", ".join(f"{v:.1f}" for v in values)


def evaluate(mpc: Any, nominal: Any, pd: Any, tasks: tuple[str, str] = ("cart", "ee"),
             late_from: float = LATE_FROM) -> dict:
    """Measure the three claims on three runs (objects with t, u, y, yd as from ``load_run``).

    Each claim has ``holds`` (True, False, or None when the runs are too short to tell) and
    ``parts``: [ok, what was measured] for each part of the claim.
    """
    out: dict[str, dict] = {}
    over = [v for v in overshoots(mpc, tasks[1]) if v is not None]
    parts: list[tuple[bool | None, str]] = [_faster(mpc, nominal, t) for t in tasks]
    parts.append((max(over, default=0.0) <= OVERSHOOT_SMALL,
                  f"largest overshoot of {tasks[1]}: {100 * max(over, default=0.0):.0f}% of the step "
                  f"(small: <= {100 * OVERSHOOT_SMALL:.0f}%)"))
    out["a"] = {"claim": "MPC converges faster than the nominal law for tasks 1 and 2, small overshoot on task 2",
                "holds": _verdict(parts), "parts": parts}

    step_times = [float(mpc.t[a]) for a, _ in _windows(mpc, tasks[0])]
    sm, sn, sp = spikes(mpc, step_times), spikes(nominal, step_times), spikes(pd, step_times)
    late = mpc.t >= late_from
    if late.any():
        rms = lambda r: float(np.sqrt(np.mean(np.sum(r.u[r.t >= late_from] ** 2, axis=1))))
        ratio = rms(mpc) / max(rms(nominal), 1e-12)
        parts = [(ratio <= SIMILAR_RATIO, f"RMS |u| from t = {late_from:g} s: MPC / nominal = {ratio:.2f} "
                                          f"(similar or smaller: <= {SIMILAR_RATIO})"),
                 (None, f"peak |u| after each set-point change: MPC {_spikes_text(sm)}; nominal {_spikes_text(sn)}")]
        holds = _verdict(parts)
    else:
        parts, holds = [(False, f"the run ends before t = {late_from:g} s")], None
    out["b"] = {"claim": f"MPC inputs show spikes at set-point changes, but from t = {late_from:g} s are "
                         "similar to or smaller than the nominal law's", "holds": holds, "parts": parts}

    parts = [_faster(mpc, pd, t) for t in tasks]
    parts.append((sm[0] > sp[0], f"peak |u| at t = 0: MPC {sm[0]:.1f} against PD {sp[0]:.1f}"))
    if len(sm) > 1:
        parts.append((all(a < b for a, b in zip(sm[1:], sp[1:])),
                      f"peaks at the later changes: MPC {_spikes_text(sm[1:])} against PD {_spikes_text(sp[1:])}"))
    out["c"] = {"claim": "MPC converges slightly faster than PD, with a larger spike at t = 0 and smaller "
                         "spikes at later set-point changes", "holds": _verdict(parts), "parts": parts}
    return out


def report(claims: dict) -> str:
    """The claims as Markdown lines: the verdict, then every measured part ticked or not."""
    lines = []
    for key, c in claims.items():
        verdict = {True: "HOLDS", False: "does not hold", None: "not measurable (run too short)"}[c["holds"]]
        lines.append(f"({key}) {c['claim']}: **{verdict}**")
        mark = {True: "[x] ", False: "[ ] ", None: ""}
        lines += [f"    - {mark[ok]}{text}" for ok, text in c["parts"]]
    return "\n".join(lines)
