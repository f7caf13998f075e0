"""The rescue of a level's SQP result that the restoration would replace by its warm start
(``LexMPC(sqp_rescue=R)``, lexmpc/controllers/mpc/level.py): the SQP goes on from its iterate for up to
R more iterations, the restoration still anchored at the warm start. On the case study's scenario 9
(an initial configuration of ``lexmpc.experiments.optimality``'s 64) the realtime mode's two iterations
leave level 1's plan past its terminal bound at most steps and the restoration keeps the warm start:
its J is 3.9 times the converged mode's over 10 s."""
import numpy as np
import pytest

from lexmpc import LexMPC, load_problem
from lexmpc.controllers.rows import PRIORITY_TOL
from lexmpc.exceptions import SpecError
from lexmpc.experiments.bench import row_violations
from lexmpc.experiments.optimality import scenario_q0


def scenario(index, duration):
    base = load_problem("cart-arm", {"duration": duration})
    q0 = scenario_q0(np.asarray(base.params["q0"], float), index, 0)
    return load_problem("cart-arm", {"duration": duration, "q0": q0.tolist()})


def mpc(problem, **kw):
    return LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime", **kw)


def warm_starts(log, level=1):
    return sum(str(lv.status) == "warm_start" for r in log.results for lv in r.levels if lv.level == level)


@pytest.mark.parametrize("compiled_sqp", [None, False])
def test_the_rescue_ends_the_realtime_modes_stall_and_keeps_every_row(compiled_sqp):
    """Over 2 s of scenario 9 the realtime mode keeps level 1's warm start at most steps without the
    rescue and at almost none with it, for a J well below; the first-step rows hold in both to
    PRIORITY_TOL (the applied last-level input keeps level 1's to it), on the compiled SQP and on the
    Python loop alike."""
    problem = scenario(9, 2.0)
    plain, rescued = mpc(problem, compiled_sqp=compiled_sqp), mpc(problem, compiled_sqp=compiled_sqp, sqp_rescue=8)
    a, b = problem.simulate(plain, progress=False), problem.simulate(rescued, progress=False)
    J = [log.metrics(problem.params["phi"], {t.name: t.cost_weight for t in problem.hierarchy.tasks})["J"]
         for log in (a, b)]
    assert warm_starts(a) > 50 and warm_starts(b) <= 5
    assert rescued.info()["rescues"] > 10 and plain.info()["rescues"] == 0
    assert J[1] < 0.8 * J[0]
    for log in (a, b):
        rows = row_violations(problem, log)
        assert log.fallbacks == 0 and rows["clf_rows"] <= PRIORITY_TOL * 1.001     # to its scale's rounding
        assert rows["priority_rows"] <= PRIORITY_TOL


def test_the_compiled_rescue_gives_the_python_loops_inputs():
    """The compiled SQP with its rescue stepped on the states of the Python loop's closed loop (each
    with its own memory) gives its inputs to rounding, rescued steps included."""
    problem = scenario(9, 0.4)
    native, python = mpc(problem, sqp_rescue=8), mpc(problem, sqp_rescue=8, compiled_sqp=False)
    if native.level_sqp != "c":
        pytest.skip(f"the compiled SQP is unavailable here: {native.level_sqp_reason}")
    log = problem.simulate(python, progress=False)
    worst = max(float(np.max(np.abs(native.step(float(t), x, problem.references()).u - u)))
                for t, x, u in zip(log.t, log.x, log.u))
    assert python.info()["rescues"] > 0 and native.info()["rescues"] > 0
    assert worst <= 1e-8


def test_no_rescue_is_the_default_and_zero_is_none():
    problem = load_problem("cart-arm", {"duration": 0.2})
    a, b = mpc(problem), mpc(problem, sqp_rescue=0)
    la, lb = problem.simulate(a, progress=False), problem.simulate(b, progress=False)
    assert np.array_equal(la.u, lb.u) and a.info()["sqp_rescue"] == 0 and a.info()["rescues"] == 0


@pytest.mark.parametrize("bad", [-1, 2.5, "eight", True])
def test_a_bad_rescue_count_is_refused_by_name(bad):
    problem = load_problem("cart-arm", {"duration": 0.2})
    with pytest.raises(SpecError, match="sqp_rescue"):
        mpc(problem, sqp_rescue=bad)
