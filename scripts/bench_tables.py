"""The tables of docs/realtime.md and the README's real-time section, printed from a ``lexmpc bench``
result (default docs/bench/bench.json), so that the pages show what the benchmark measured.

    python scripts/bench_tables.py [docs/bench/bench.json]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def fmt(v: float, digits: int = 1) -> str:
    return f"{v:.{digits}f}"


def timing_line(what: str, r: dict) -> str:
    """``what`` and a closed loop's median and p99 step time and its fallbacks."""
    t = r["timing"]
    return f"{what} {t['median_ms']:.1f} ms median, p99 {t['p99_ms']:.1f}, fallbacks {r['fallbacks']}"


def in_turn(what: str, it: dict) -> str:
    """The line of an ``interleaved`` result: the compiled and the Python loop stepped in turn."""
    return (f"{what}, the two loops stepped in turn on the same states: compiled {it['compiled']['median_ms']:.1f} "
            f"ms, Python {it['python']['median_ms']:.1f} ms median ({it['ratio_of_medians']:.1f}x)")


def rows(v: float) -> str:
    return "0" if v == 0 else f"{v:.1g}"


def modes_table(b: dict) -> list[str]:
    out = ["| mode | median [ms] | p95 | p99 | max | feedback latency, median / p99 [ms] | J (10 s) | J vs converged "
           "| J at 1 s vs converged | row violations (CLF / priority) | fallbacks | deadline hits |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    conv = b["modes"].get("converged")
    runs = dict(b["modes"])
    if "python_sqp" in b:                  # runs since the realtime mode compiles its SQP loop
        runs["realtime, SQP in Python"] = b["python_sqp"]
    for mode, r in runs.items():
        t, lat, v = r["timing"], r["latency"], r["violations"]
        latency = f"{fmt(lat['median_ms'], 2)} / {fmt(lat['p99_ms'], 2)}" if r["prepared_levels"] else "= step"
        rel = f"{100 * r['J_relative_to_converged']:+.1f}%" if "J_relative_to_converged" in r else ""
        at1 = f"{100 * (r['J_at_s']['1'] / conv['J_at_s']['1'] - 1):+.1f}%" if conv and '1' in conv['J_at_s'] else ""
        out.append(f"| {mode} | {fmt(t['median_ms'])} | {fmt(t['p95_ms'])} | {fmt(t['p99_ms'])} | {fmt(t['max_ms'])} "
                   f"| {latency} | {fmt(r['J'])} | {rel} | {at1} | {rows(v['clf_rows'])} / {rows(v['priority_rows'])} "
                   f"| {r['fallbacks']} | {r['deadline_hits']} |")
    return out


def compiled_sqp_lines(b: dict) -> list[str]:
    """Where each mode's SQP loop ran, and the compiled SQP's parts (runs since the codegen mode compiles it)."""
    out = []
    for mode, r in b["modes"].items():
        if "level_sqp" in r:
            out.append(f"- {mode}: QP {r['qp']}, SQP loop in {'C' if r['level_sqp'] == 'c' else 'Python'}")
        parts = r.get("compiled_sqp_ms_per_step")
        if parts:
            out.append("  - the compiled SQP, mean ms per step: " + ", ".join(f"{k} {v:.2f}" for k, v in parts.items()))
    inter = b.get("python_sqp", {}).get("interleaved")
    if inter:                              # runs since the two loops are also stepped in turn
        out.append(f"- realtime, the compiled and the Python loop stepped in turn on the same states: "
                   f"{inter['compiled']['median_ms']:.2f} and {inter['python']['median_ms']:.2f} ms median "
                   f"({inter['ratio_of_medians']:.1f}x), p99 {inter['compiled']['p99_ms']:.2f} and "
                   f"{inter['python']['p99_ms']:.2f} ms; largest input difference {inter['max_abs_u_difference']:.1e}")
    return out


def growth_table(b: dict) -> list[str]:
    g = b["growth"]
    if "dense" not in g["intervals"][0]:   # runs before the Riccati factorization: four columns
        out = ["| N | condensed QP [ms] | sparse QP [ms] | the mode's default [ms] |", "| --- | --- | --- | --- |"]
        for r in g["intervals"]:
            out.append(f"| {r['N']} | {fmt(r['condensed']['median_ms'])} | {fmt(r['sparse']['median_ms'])} "
                       f"| {fmt(r['median_ms'])} |")
        ratios = (f"({g['ratio_N100_over_N25_condensed']:.1f} condensed, "
                  f"{g['ratio_N100_over_N25_sparse']:.1f} sparse)")
    else:
        out = ["| N | the mode's default: compiled loop, Riccati [ms] | compiled loop, dense Cholesky [ms] "
               "| Python loop, condensed QP [ms] | Python loop, sparse QP [ms] |", "| --- | --- | --- | --- | --- |"]
        for r in g["intervals"]:
            out.append(f"| {r['N']} | {fmt(r['median_ms'])} | {fmt(r['dense']['median_ms'])} "
                       f"| {fmt(r['condensed']['median_ms'])} | {fmt(r['sparse']['median_ms'])} |")
        ratios = (f"({g['ratio_N100_over_N25_dense']:.1f} dense, {g['ratio_N100_over_N25_condensed']:.1f} and "
                  f"{g['ratio_N100_over_N25_sparse']:.1f} on the Python loop)")
    out.append("")
    out.append(f"N = 100 / N = 25: {g['ratio_N100_over_N25']:.1f} for the default choice {ratios}. "
               "Levels: " + ", ".join(f"{r['levels']}" for r in g["levels"]) + " levels: "
               + ", ".join(fmt(r["median_ms"]) for r in g["levels"]) + " ms.")
    if "interleaved" in g:                 # runs since N = 100 and N = 25 are also stepped in turn
        gi = g["interleaved"]
        line = (f"Stepped in turn on the same states: N = 100 {fmt(gi['median_ms'])} ms, N = 25 "
                f"{fmt(gi['base_median_ms'])} ms median, N = 100 / N = 25: {gi['ratio']:.1f}.")
        if "ratio_per_qp" in gi:           # runs since the QP iterations are timed and the stalls counted
            line += (f" Per QP iteration (linearization, factorization, QP; level_sqp.c's timers): "
                     f"{gi['ms_per_qp']:.3f} and {gi['base_ms_per_qp']:.3f} ms, N = 100 / N = 25: "
                     f"{gi['ratio_per_qp']:.1f}; QPs per step {gi['qps_per_step']:.1f} and "
                     f"{gi['base_qps_per_step']:.1f}; "
                     f"level solves whose line search stalled: {100 * gi['stalled_fraction']:.0f}% and "
                     f"{100 * gi['base_stalled_fraction']:.0f}%.")
        out.append(line)
    return out


def parts_table(b: dict) -> list[str]:
    """The parts of a step (``b["parts"]``, or the Panda's ``b["panda"]["parts"]``), compiled and numpy."""
    c, n = b["parts"]["compiled"]["median_ms"], b["parts"]["numpy"]["median_ms"]
    out = ["| part | compiled | numpy |", "| --- | --- | --- |"]
    for k in c:
        if k != "whole step":
            out.append(f"| {k} | {c[k]:.2f} | {n.get(k, 0.0):.2f} |")
    out.append(f"| **whole step** | **{c['whole step']:.2f}** | **{n['whole step']:.2f}** "
               f"({n['whole step'] / c['whole step']:.1f}x) |")
    return out


def optimality_table(results: list[dict]) -> list[str]:
    """The realtime mode against converged over scenarios (``b["optimality"]``), one row per formulation;
    with members (each scenario also from copies of its initial state moved by 1e-9) the ratio of the
    modes' mean J over a scenario's members and how far J moves over them (the loops' own chaos).
    """
    ens = all(r.get("members", 1) > 1 for r in results)        # one bench run: the same members in each
    head = ("| formulation | closed loops | J realtime / converged: mean (std) | range | first second: mean "
            "| range | level 1 at the same states: total gap, mean (max) | per-step gap, median / largest p95 |")
    rule = "| --- | --- | --- | --- | --- | --- | --- | --- |"
    if ens:
        head += (" members a scenario | ratio of the members' mean J: mean (range) "
                 "| J's spread over members, converged / realtime: mean (max) |")
        rule += " --- | --- | --- |"
    out = [head, rule]
    for r in results:
        jr, j1, same = r["J_ratio"], r["J_ratio_1s"], r["same_states"]
        name = "the paper's (no rate term)" if r["rate_weight"] == 0 else f"rate_weight = {r['rate_weight']:g}"
        row = (f"| {name} | {len(r['closed_loops'])} x {r['duration_s']:g} s | {jr['mean']:.3f} ({jr['std']:.3f}) "
               f"| {jr['min']:.3f} .. {jr['max']:.3f} | {j1['mean']:.3f} | {j1['min']:.3f} .. {j1['max']:.3f} "
               f"| {100 * same['total_gap_mean']:+.2f}% ({100 * same['total_gap_max']:+.2f}%) "
               f"| {100 * same['gap_median_of_medians']:+.2f}% / {100 * same['gap_p95_max']:+.1f}% |")
        if ens:
            rm, sp = r["J_ratio_of_means"], r["member_spread"]
            row += (f" {r['members']} | {rm['mean']:.3f} ({rm['min']:.3f} .. {rm['max']:.3f}) "
                    f"| {100 * sp['converged']['mean']:.1f}% ({100 * sp['converged']['max']:.1f}%) / "
                    f"{100 * sp['mode']['mean']:.1f}% ({100 * sp['mode']['max']:.1f}%) |")
        out.append(row)
    return out


def main() -> None:
    path = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/bench/bench.json")
    b = json.loads(path.read_text())
    print("\n".join(modes_table(b)))
    print()
    if any("level_sqp" in r for r in b["modes"].values()):
        print("\n".join(compiled_sqp_lines(b)))
        print()
    ref = b.get("reference", {})
    if "ipopt" in ref:
        print(f"IPOPT {ref['ipopt']['median_ms']:.1f} ms median over {ref['states']} states; converged cold "
              f"{ref['converged_cold']['median_ms']:.1f} ms ({ref['ratio_ipopt_over_converged_cold']:.1f}x), in its "
              f"closed loop {ref['converged_closed_loop']['median_ms']:.1f} ms "
              f"({ref['ratio_ipopt_over_converged_closed_loop']:.1f}x); largest input difference "
              f"{ref['max_abs_u_difference_cold']:.1e}")
        print()
    if "growth" in b:
        print("\n".join(growth_table(b)))
        print()
    if "parts" in b:
        print("\n".join(parts_table(b)))
        print()
    p = b.get("panda", {})
    if "timing" in p:
        loop = f" (SQP loop in {'C' if p['level_sqp'] == 'c' else 'Python'})" if "level_sqp" in p else ""
        print(f"Panda: realtime{loop} {p['timing']['median_ms']:.1f} ms median, p99 {p['timing']['p99_ms']:.1f}, "
              f"fallbacks {p['fallbacks']}; rti step {p['rti']['timing']['median_ms']:.1f} ms, feedback latency "
              f"{p['rti']['latency']['median_ms']:.1f} ms median, p99 {p['rti']['latency']['p99_ms']:.1f}, fallbacks "
              f"{p['rti']['fallbacks']}")
        if "speed_probe_s" in p:            # runs since the probes around the Panda's loop were added
            sp = p["speed_probe_s"]
            print(f"(the machine's speed just before the Panda's realtime loop {sp['before']:.3f} s, just after "
                  f"{sp['after_realtime']:.3f} s)")
    if "python_sqp" in p:
        py = p["python_sqp"]
        print(timing_line("Panda, the realtime mode's SQP in Python:", py))
        if "interleaved" in py:
            print(in_turn("Panda", py["interleaved"]))
    if "joint_limits" in p:
        jl = p["joint_limits"]
        loop = {"c": " (SQP loop in C)", "python": " (SQP loop in Python)"}.get(jl.get("level_sqp", ""), "")
        print(timing_line(f"Panda with the URDF's joint limits (barrier rows): realtime{loop}", jl))
        if "interleaved" in jl:
            it = jl["interleaved"]
            print(f"{in_turn('Panda with joint limits', it)}, largest input difference "
                  f"{it['max_abs_u_difference']:.1e}")
        if jl.get("compiled_sqp_ms_per_step"):
            print("  the compiled SQP, mean ms per step: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in jl["compiled_sqp_ms_per_step"].items()))
        if "converged" in jl:
            cv = jl["converged"]
            where = {"c": "C", "python": "Python"}.get(cv["level_sqp"], cv["level_sqp"])
            print(f"Panda with joint limits, the converged mode (SQP loop in {where}): "
                  f"{cv['timing']['median_ms']:.1f} ms median, fallbacks "
                  f"{cv['fallbacks']}; J realtime / converged {jl['J']:.3f} / {cv['J']:.3f} = "
                  f"{jl['J_ratio_realtime_over_converged']:.4f}")
    if "joint_limits_binding" in p:
        jb = p["joint_limits_binding"]
        print(timing_line(f"Panda with velocity limits of {jb['dq_max']:g} rad/s that bind (|dq| up to "
                          f"{jb['max_abs_dq']:.3f}): realtime", jb))
        if jb.get("compiled_sqp_qps"):
            print("  its QPs: " + ", ".join(f"{k} {v}" for k, v in jb["compiled_sqp_qps"].items()))
    if "binding_limits" in b:
        bl = b["binding_limits"]
        for what, r in (("the exact projection first", bl["exact_projection"]),
                        ("the slack QP alone", bl["slack_qp_only"])):
            qps = r.get("compiled_sqp_qps", {})
            print(timing_line(f"Point mass with velocity limits that bind, safety filters by {what}:", r)
                  + "; projections " + ", ".join(f"{k} {v}" for k, v in r["projections"].items())
                  + ("; QPs " + ", ".join(f"{k} {v}" for k, v in qps.items()) if qps else ""))
    if "codegen" in p:
        cg = p["codegen"]
        print(f"Panda in the codegen mode (SQP loop in {'C' if cg['level_sqp'] == 'c' else 'Python'}, QP {cg['qp']}): "
              f"{cg['timing']['median_ms']:.1f} ms median, p99 {cg['timing']['p99_ms']:.1f}, "
              f"fallbacks {cg['fallbacks']}")
        if cg.get("compiled_sqp_ms_per_step"):
            print("  the compiled SQP, mean ms per step: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in cg["compiled_sqp_ms_per_step"].items()))
    if "parts" in p:
        print()
        print("\n".join(parts_table(p)))
    if "optimality" in b:
        print()
        print("\n".join(optimality_table(b["optimality"])))
    if "speed_probe_s" in b:
        print()
        probes = ", ".join(f"{k.replace('_', ' ')} {v:.3f} s" for k, v in b["speed_probe_s"].items())
        print("The machine's speed during the run (`lexmpc.experiments.bench.speed_probe`, a fixed Python loop; "
              f"lower is faster): {probes}")


if __name__ == "__main__":
    main()
