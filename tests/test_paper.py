"""Acceptance tests of the section-5 reproduction (formation_env.baselines.paper)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from formation_env.baselines.paper import SCENARIOS, initial_state, run_scenario, simulate
from formation_env.control import ControllerParams

REQUIRED_KEYS = {
    "scenario",
    "dynamics",
    "n_robots",
    "max_final_distance",
    "chain_spring_error",
    "min_pair_distance",
    "passed",
}


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_acceptance(scenario) -> None:
    """Each of the six: on the curve by 20 s and staying there to 40 s, springs at d_des,
    no two robots closer than 0.03, no NaN, actuators within limits."""
    params = ControllerParams()
    record, result, _ = run_scenario(scenario, params)
    tol = 0.02 if scenario.dynamics == "point" else 0.05
    spring_tol = 0.02 if scenario.dynamics == "point" else 0.04
    assert record["max_final_distance"] <= tol
    assert record["chain_spring_error"] <= spring_tol
    assert record["connected"]
    assert record["min_pair_distance"] >= 0.03
    assert record["nan_free"] and record["within_limits"]
    assert record["passed"]
    cmds = result.commands
    if scenario.dynamics == "point":
        assert np.all(np.linalg.norm(cmds, axis=-1) <= params.v_max + 1e-9)
    else:
        assert np.all(np.abs(cmds[..., 0]) <= params.v_max + 1e-9)
        assert np.all(np.abs(cmds[..., 1]) <= params.w_max + 1e-9)
    assert REQUIRED_KEYS <= set(record)


def test_scenarios_match_the_paper() -> None:
    rows = [(s.n_robots, s.shape, s.dynamics, s.figure) for s in SCENARIOS]
    assert rows == [
        (1, "star", "point", 5),
        (5, "ellipse", "point", 6),
        (6, "star", "point", 7),
        (1, "star", "unicycle", 8),
        (5, "ellipse", "unicycle", 9),
        (6, "star", "unicycle", 10),
    ]
    start = initial_state(SCENARIOS[0], np.random.default_rng(0))
    assert np.allclose(start, [[[2.5, -2.0]]])
    group = initial_state(SCENARIOS[5], np.random.default_rng(0))
    assert group.shape == (1, 6, 3)


def test_simulate_validates_input() -> None:
    from formation_env.shapes import get_shape

    shape = get_shape("ellipse")
    with pytest.raises(ValueError):
        simulate(shape, ControllerParams(), np.zeros((3, 2)))
    with pytest.raises(ValueError):
        simulate(shape, ControllerParams(), np.zeros((1, 3, 2)), t_end=-1.0)


def test_printed_law_measured_shortfall() -> None:
    """The printed law (errata applied) misses at least one bar; our defaults do not."""
    printed = ControllerParams.printed()
    recs = [run_scenario(s, printed)[0] for s in SCENARIOS if s.n_robots > 1]
    assert not all(r["passed"] for r in recs)


def test_cli_paper_json(tmp_path, capsys) -> None:
    from formation_env.cli import main

    rc = main(["paper", "--out", str(tmp_path), "--json"])
    out = capsys.readouterr().out
    records = json.loads(out)
    assert rc == 0
    assert len(records) == 6
    for r in records:
        assert REQUIRED_KEYS <= set(r)
        assert r["passed"] is True
        assert r["min_pair_distance"] is None or r["min_pair_distance"] >= 0.03
        assert math.isfinite(r["max_final_distance"])
    assert (tmp_path / "paper_results.md").exists()
    assert (tmp_path / "paper_results.json").exists()
    assert len(list(tmp_path.glob("paper_*.png"))) == 6


def test_seed_sweep_and_cli(capsys) -> None:
    from formation_env.baselines.paper import ABLATIONS, seed_sweep, sweep_markdown
    from formation_env.cli import main

    assert "printed law" in ABLATIONS and "our defaults" in ABLATIONS
    recs = seed_sweep(ControllerParams(), 2, scenarios=SCENARIOS[:2])
    assert [r["runs"] for r in recs] == [1, 2]
    assert all(r["passed"] == r["runs"] for r in recs)
    assert "| our |" in sweep_markdown({"our": recs})
    rc = main(["paper", "--seeds", "1", "--json"])
    sweeps = json.loads(capsys.readouterr().out)
    assert rc == 0 and len(sweeps["this configuration"]) == 6
