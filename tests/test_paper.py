"""The README's main job on a short horizon: the paper's formulation and the recommended settings side
by side, in the table, the figures and the claims."""

import json

import pytest

pytest.importorskip("matplotlib")

from lexmpc.experiments.paper import PAPER_FORMULATION, PAPER_RUNS, reproduce  # noqa: E402


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    return out, reproduce(out, ["eps.cart=3.5"], duration=0.4, quiet=True, progress="none")


def test_every_run_is_written_with_its_formulation(paper):
    out, results = paper
    assert list(results["summaries"]) == [folder for folder, _, _ in PAPER_RUNS]
    for folder, controller, as_paper in PAPER_RUNS:
        summary = json.loads((out / folder / "summary.json").read_text())
        params = summary["parameters"]
        assert summary["controller"] == controller and params["eps.cart"] == 3.5   # the caller's override
        if as_paper:
            assert params["rate_weight"] == 0.0 and params["pointwise_reference"] == "zero"
        else:                                                                     # the problem's defaults
            assert params["rate_weight"] == 0.01 and params["pointwise_reference"] == "gravity"


def test_the_table_and_the_claims_have_both_mpcs(paper):
    out, results = paper
    table = (out / "table.md").read_text()
    assert "| mpc, rate_weight = 0.01 |" in table and "| pointwise, u_ref = gravity |" in table
    assert "measured on the paper's MPC" in table and "measured on mpc, rate_weight = 0.01" in table
    saved = json.loads((out / "results.json").read_text())
    assert set(saved["claims"]) == set(saved["claims_recommended"])
    for folder in ("mpc-vs-nominal", "mpc-vs-pd", "pointwise"):
        assert (out / "figures" / folder / "inputs.png").is_file()


def test_a_key_the_caller_sets_is_not_overridden_by_the_paper_formulation(tmp_path):
    results = reproduce(tmp_path, ["rate_weight=0.02"], duration=0.06, quiet=True, progress="none")
    weights = {folder: s["parameters"]["rate_weight"] for folder, s in results["summaries"].items()}
    assert set(weights.values()) == {0.02}
    assert all(s["parameters"]["pointwise_reference"] == PAPER_FORMULATION["pointwise_reference"]
               for folder, s in results["summaries"].items() if folder in ("mpc", "pointwise"))
