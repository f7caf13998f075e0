"""The closed loop without the plugin layer: a system, a hierarchy and references written in a few
lines, simulated by ``lexmpc.simulate``, its Log plotted in memory and turned into a table; the
plugin path (Problem.simulate) is the same loop."""

import numpy as np
import pytest

import lexmpc as lm
from lexmpc.runs import load_run, write_run


class DoubleIntegrator(lm.System):
    """Two unit masses on a line, uncoupled: M = I, no gravity."""

    name = "double-integrator"
    coordinate_names = ("a", "b")
    input_names = ("fa", "fb")

    def mass_matrix(self, q):
        return np.broadcast_to(np.eye(2), np.shape(q)[:-1] + (2, 2)).astype(np.result_type(q, float))

    def bias(self, q, dq):
        return np.zeros(np.broadcast_shapes(np.shape(q), np.shape(dq)), dtype=np.result_type(q, dq, float))

    def gravity(self, q):
        return np.zeros(np.shape(q), dtype=np.result_type(q, float))


@pytest.fixture
def setup():
    system = DoubleIntegrator()
    spec = lm.Hierarchy([[lm.Task("a", lm.Coordinate(system, "a"), clf_epsilon=0.3)],
                         [lm.Task("both", lm.Posture(system, name="both"), clf_epsilon=0.3)]])
    refs = lm.References(spec, {"a": [1.0], "both": [-1.0, 0.5]})
    return system, spec, refs


def test_simulate_without_a_problem_plugin(setup):
    system, spec, refs = setup
    log = lm.simulate(system, lm.MinNormLaw(system, spec), system.state([0.0, 0.0]), refs, duration=6.0)
    assert len(log.t) == 300 and not log.diverged and log.fallbacks == 0
    assert abs(log.y["a"][-1, 0] - 1.0) < 1e-2            # level 1 reached
    assert abs(log.y["both"][-1, 1] - 0.5) < 1e-2         # level 2 gets b, the direction level 1 leaves
    assert abs(log.y["both"][-1, 0] - 1.0) < 1e-2         # and not a: strict priority
    m = log.metrics()
    assert m["J"] > 0 and set(m["iae"]) == {"a", "both"} and m["time_to_halve"]["a"][0] is not None


def test_simulate_refuses_what_is_not_references(setup):
    system, spec, refs = setup
    with pytest.raises(lm.SpecError) as e:
        lm.simulate(system, lm.MinNormLaw(system, spec), system.state([0.0, 0.0]), {"a": [1.0]}, duration=1.0)
    assert e.value.field == "references"
    with pytest.raises(lm.SpecError) as e:
        lm.simulate(system, lm.MinNormLaw(system, spec), [0.0, np.nan, 0, 0], refs, duration=1.0)
    assert e.value.field == "x0"


def test_the_plugin_path_is_the_same_loop():
    problem = lm.load_problem("point-mass", {"duration": 1.0})
    a = problem.simulate(problem.controller("nominal"), progress=False)
    x0, refs = problem.scenario.validated(problem.system, problem.hierarchy)
    b = lm.simulate(problem.system, problem.controller("nominal"), x0, refs, 1.0, dt=problem.scenario.dt,
                    substeps=problem.scenario.substeps)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


def test_one_call_convention_for_every_controller():
    problem = lm.load_problem("point-mass")
    refs, x = problem.references(), problem.system.state([0.1, -0.2], [0.3, 0.0])
    for name in lm.CONTROLLERS:
        ctrl = problem.controller(name)
        result = ctrl.step(0.0, x, refs)
        assert isinstance(result, lm.StepResult) and all(isinstance(s, lm.Status) for s in result.status)
        ctrl.reset()                                 # the MPC remembers its last solution
        assert np.array_equal(ctrl(0.0, x, refs), result.u), name


def test_a_log_is_plotted_in_memory_and_becomes_a_table(setup, tmp_path):
    pytest.importorskip("matplotlib")
    from lexmpc import plotting
    system, spec, refs = setup
    log = lm.simulate(system, lm.PDLaw(system, spec), system.state([0.0, 0.0]), refs, duration=1.0)
    fig = plotting.task_figure(log, "both")
    assert len(fig.axes) == 2
    plotting.pyplot().close(fig)
    paths = plotting.save_all([log], tmp_path / "figs")
    assert [p.name for p in paths] == ["task_a.png", "task_both.png", "inputs.png"]
    pd = pytest.importorskip("pandas")
    frame = log.to_dataframe()
    assert isinstance(frame, pd.DataFrame) and len(frame) == len(log.t)
    header, _ = log.columns()
    assert list(frame.columns) == header + ["status", "fallback"] and set(frame["status"]) == {"ok"}


def test_a_written_run_reads_back(tmp_path):
    problem = lm.load_problem("point-mass", {"duration": 0.5})
    log = problem.simulate(problem.controller("pd"), progress=False)
    summary = write_run(problem, log, tmp_path / "run")
    run = load_run(tmp_path / "run")
    assert summary["steps"] == len(run.t) == len(log.t)
    assert np.allclose(run.u, log.u, rtol=1e-9, atol=1e-12) and run.tasks == ["x", "position"]
    assert list(run.extra["status"]) == ["ok"] * len(log.t)
