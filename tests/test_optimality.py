"""The optimality measure of the fast modes (lexmpc/experiments/optimality.py): converged against
itself on its own states has no gap at all, the scenarios are reproducible, and a fast mode's level-1
plans are costed on the same problem as converged's."""
import numpy as np
import pytest

from lexmpc import LexMPC, load_problem
from lexmpc.experiments.optimality import PERTURBATION, Q0_SPREAD, level1_costs, member_q0, run, scenario_q0


def test_converged_against_itself_has_no_gap():
    """Stepped on its own closed loop's states (told the inputs it applied), the converged mode makes
    the same plans, so every level-1 gap and the J ratio are exactly 0 and 1: the judge costs both on
    one problem, with the rate terms of the applied inputs."""
    r = run("converged", scenarios=1, duration=0.3, rate_weight=0.01, echo=lambda _: None)
    same = r["closed_loops"][0]["same_states"]
    assert same["states"] == 15
    assert same["total_gap"] == 0.0 and same["gap_max"] == 0.0 and same["gap_min"] == 0.0
    assert r["J_ratio"]["mean"] == 1.0
    loop = r["closed_loops"][0]
    parts = loop["parts_converged"]
    assert parts == loop["parts_mode"] and r["total_variation_ratio"]["mean"] == 1.0
    assert abs(parts["effort"] + parts["tracking"] - loop["J_converged"]) < 1e-12 * loop["J_converged"]
    assert parts["effort"] > 0 and parts["tracking"] > 0 and parts["total_variation"] > 0


def test_scenarios_are_reproducible_and_within_the_spread():
    q0 = np.array([0.0, np.pi / 6, np.pi / 3])
    assert np.array_equal(scenario_q0(q0, 0), q0)
    a, b = scenario_q0(q0, 3, seed=1), scenario_q0(q0, 3, seed=1)
    assert np.array_equal(a, b) and not np.array_equal(a, scenario_q0(q0, 4, seed=1))
    assert np.all(np.abs(a - q0) <= Q0_SPREAD)


def test_members_are_reproducible_tiny_moves_of_the_scenario():
    q0 = np.array([0.0, np.pi / 6, np.pi / 3])
    assert np.array_equal(member_q0(q0, 0, seed=2, index=3), q0)
    a, b = member_q0(q0, 1, seed=2, index=3), member_q0(q0, 1, seed=2, index=3)
    assert np.array_equal(a, b) and not np.array_equal(a, q0)
    assert not np.array_equal(a, member_q0(q0, 2, seed=2, index=3))
    assert not np.array_equal(a, member_q0(q0, 1, seed=2, index=4))
    assert np.all(np.abs(a - q0) < 10 * PERTURBATION)


def test_converged_against_itself_over_members_has_equal_means_and_spreads():
    """With members, both modes run from the same moved initial states; converged against itself has a
    ratio of means of exactly 1 and the same spread, and member 0 is the scenario's own loop."""
    r = run("converged", scenarios=1, duration=0.2, members=3, echo=lambda _: None)
    ens = r["closed_loops"][0]["members"]
    assert len(ens["J_converged"]) == 3 and ens["J_converged"] == ens["J_mode"]
    assert ens["J_converged"][0] == r["closed_loops"][0]["J_converged"]
    assert len(set(ens["J_converged"])) == 3          # each member ran from its own moved start
    assert ens["J_ratio_of_means"] == 1.0 and ens["spread_converged"] == ens["spread_mode"]
    assert r["members"] == 3 and r["J_ratio_of_means"]["mean"] == 1.0 and r["perturbation"] == PERTURBATION
    assert r["member_spread"]["converged"] == r["member_spread"]["mode"]


def test_the_converged_modes_compiled_loop_against_its_python_loop_has_no_gap():
    """``mode_options`` reach the compared mode alone: the converged mode on its compiled SQP, which
    makes the Python loop's plans to rounding, against the Python loop gives a ratio of 1 to 1e-9 and
    records what it was given."""
    pytest.importorskip("casadi", reason="the compiled SQP needs the optional extra lexmpc[fast]")
    from lexmpc.exceptions import SpecError
    problem = load_problem("cart-arm")
    try:
        LexMPC(problem.system, problem.hierarchy, mode="converged", compiled_sqp=True)
    except SpecError as exc:
        pytest.skip(str(exc))
    r = run("converged", scenarios=1, duration=0.2, rate_weight=0.01, members=2, echo=lambda _: None,
            mode_options={"compiled_sqp": True})
    assert r["mode_options"] == {"compiled_sqp": True}
    assert abs(r["J_ratio"]["mean"] - 1.0) < 1e-9 and abs(r["J_ratio_of_means"]["mean"] - 1.0) < 1e-9
    assert abs(r["closed_loops"][0]["same_states"]["total_gap"]) < 1e-9


def test_realtime_plans_are_costed_as_converged_plans():
    """The realtime mode's gap over a short loop is small and its level-1 costs are those of the
    judge's NLP (the converged plan's cost is the judge's cost of the converged plan)."""
    r = run("realtime", scenarios=1, duration=0.5, echo=lambda _: None)
    same = r["closed_loops"][0]["same_states"]
    assert same["states"] == 25
    assert abs(same["total_gap"]) < 0.05
    problem = load_problem("cart-arm")
    mpc = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="converged")
    refs = problem.references()
    res = mpc.step(0.0, problem.x0, refs)
    assert res.fallback is None
    U = mpc.levels[0].last_solution[0]
    worse = U + 0.5
    cost_worse, cost_U = level1_costs(mpc, 0.0, problem.x0, refs, [worse, U])
    assert cost_worse > cost_U


def test_the_benchmark_runs_the_scenarios(tmp_path):
    """``lexmpc bench --scenarios K`` records both formulations; a bad count is refused by name."""
    import json

    from lexmpc.cli import main
    out = tmp_path / "bench.json"
    assert main(["bench", "--modes", "realtime", "--duration", "0.1", "--no-reference", "--no-growth", "--no-parts",
                 "--panda-duration", "0", "--scenarios", "1", "--scenario-duration", "0.1", "--out", str(out)]) == 0
    b = json.loads(out.read_text())
    assert [r["rate_weight"] for r in b["optimality"]] == [0.0, 0.01]
    assert b["optimality"][0]["closed_loops"][0]["same_states"]["states"] == 5
    assert main(["bench", "--scenarios", "-2", "--no-reference", "--out", str(out)]) == 2
    assert main(["bench", "--scenarios", "1", "--members", "0", "--no-reference", "--out", str(out)]) == 2


def test_the_ratios_mean_comes_with_its_95_percent_interval():
    """Student's t over the scenarios: for 1, 2, 3 the mean is 2, the std 1 and the half-width
    t_{0.975, 2} / sqrt(3) = 4.3027 / 1.7321; one value has no interval."""
    from lexmpc.experiments.optimality import ratio_statistics
    r = ratio_statistics([1.0, 2.0, 3.0])
    assert r["mean"] == 2.0 and r["std"] == 1.0 and r["min"] == 1.0 and r["max"] == 3.0
    half = 4.302652729911275 / np.sqrt(3.0)
    assert np.allclose(r["ci95"], [2.0 - half, 2.0 + half], rtol=1e-12)
    assert "ci95" not in ratio_statistics([1.5])


def test_without_the_same_states_measure_the_closed_loops_remain():
    r = run("converged", scenarios=2, duration=0.2, echo=lambda _: None, same_states_measure=False)
    assert r["same_states"] is None and all(e["same_states"] is None for e in r["closed_loops"])
    assert r["J_ratio"]["mean"] == 1.0 and r["J_ratio"]["ci95"] == [1.0, 1.0] and r["J_ratio_pooled"] == 1.0
    from lexmpc.experiments.optimality import summary_line
    assert "95% interval of the mean 1.0000 .. 1.0000" in summary_line(r) and "same states" not in summary_line(r)
