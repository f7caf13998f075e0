"""Plant/model mismatch: ``plant.KEY`` sets a parameter for the simulated plant alone; the controller
keeps its model, the log records the plant's own outputs, summary.json both parameter sets, and every
plant key is checked like the others (unknown keys, bad values, keys that leave the dynamics as they are)."""

import json

import numpy as np
import pytest

from lexmpc import SpecError, load_problem
from lexmpc.cli import main
from lexmpc.simulation import simulate


def test_the_plant_differs_and_the_controller_keeps_its_model():
    nominal = load_problem("cart-arm", {"duration": 1.0})
    heavy = load_problem("cart-arm", {"duration": 1.0, "plant.m1": 1.3})
    assert heavy.params["m1"] == 1.0 and heavy.plant.params["m1"] == 1.3 and heavy.plant_keys == ("m1",)
    assert heavy.plant_params["m1"] == 1.3 and nominal.plant_params is nominal.params
    q = np.array([0.1, 0.4, 0.9])
    assert np.allclose(heavy.system.mass_matrix(q), nominal.system.mass_matrix(q))
    assert not np.allclose(heavy.plant.system.mass_matrix(q), heavy.system.mass_matrix(q))
    ctrl = heavy.controller("nominal")
    assert ctrl.system is heavy.system
    a = nominal.simulate(nominal.controller("nominal"), progress=False)
    b = heavy.simulate(ctrl, progress=False)
    assert np.array_equal(a.x[0], b.x[0]) and not np.allclose(a.x[-1], b.x[-1])
    assert abs(a.metrics()["J"] - b.metrics()["J"]) > 1e-3 * a.metrics()["J"]
    # the same closed loop by hand: the model's controller, the plant's system integrated
    x0, refs = heavy.scenario.validated(heavy.system, heavy.hierarchy)
    c = simulate(heavy.system, heavy.controller("nominal"), x0, refs, 1.0, plant=heavy.plant.system, progress=False)
    assert np.array_equal(b.x, c.x)


def test_the_model_value_for_the_plant_is_no_mismatch():
    same = load_problem("cart-arm", {"duration": 0.5, "plant.m1": 1.0})
    base = load_problem("cart-arm", {"duration": 0.5})
    assert same.plant is None and same.plant_keys == ("m1",)
    assert np.array_equal(same.simulate(same.controller("pd"), progress=False).x,
                          base.simulate(base.controller("pd"), progress=False).x)


def test_the_log_records_the_plants_own_outputs():
    """A longer link on the plant: the recorded end-effector position is the plant's, not the model's."""
    longer = load_problem("cart-arm", {"duration": 0.2, "plant.L2": 1.2})
    log = longer.simulate(longer.controller("nominal"), progress=False)
    q = log.x[-1, :3]
    ee = next(t for t in longer.plant.hierarchy.tasks if t.name == "ee")
    model_ee = next(t for t in longer.hierarchy.tasks if t.name == "ee")
    assert np.allclose(log.y["ee"][-1], ee.output.value(q))
    assert not np.allclose(log.y["ee"][-1], model_ee.output.value(q))


@pytest.mark.parametrize("overrides, field, words", [
    ({"plant.m9": 1.0}, "plant.m9", "valid choices: plant.I1"),
    ({"plant.m1": "abc"}, "plant.m1", "cannot read"),
    ({"plant.m1": -1.0}, "plant.m1", ""),
    ({"plant.duration": 3.0}, "plant.duration", "does not change the plant's dynamics"),
    (["plant.m1=1.1", "plant.m1=1.2"], "--set", "given twice"),
])
def test_plant_keys_are_checked_like_every_key(overrides, field, words):
    with pytest.raises(SpecError) as err:
        load_problem("cart-arm", overrides)
    assert err.value.field == field and words in str(err.value)


def test_summary_json_records_both_parameter_sets(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "cart-arm", "--controller", "pd", "--duration", "0.2", "--set", "plant.m1=1.2",
                 "--set", "m0=2.5", "--out", str(out), "--progress", "none"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["parameters"]["m1"] == 1.0 and summary["plant_parameters"]["m1"] == 1.2
    assert summary["parameters"]["m0"] == summary["plant_parameters"]["m0"] == 2.5
    assert summary["plant_overridden"] == ["plant.m1"] and "m0" in summary["overridden"]
    assert main(["run", "cart-arm", "--controller", "pd", "--duration", "0.2", "--set", "plant.m7=1",
                 "--out", str(tmp_path / "bad"), "--progress", "none"]) != 0
    assert "plant.m7" in capsys.readouterr().err
