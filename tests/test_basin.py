"""Tests of the basin-of-attraction study (formation_env.baselines.basin)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from formation_env.baselines.basin import basin_study, sample_starts
from formation_env.shapes import get_shape, random_shape

STARTS = 200  # test size; the full study uses 2000


@pytest.mark.parametrize("name", ["star", "spiky_star", "heart", "lshape", "quadrangle"])
def test_robust_law_reaches_the_curve_from_anywhere(name: str) -> None:
    shape = get_shape(name)
    res = basin_study(shape, "robust", STARTS, np.random.default_rng(7))
    assert res.success_rate >= 0.999, res.summary()
    assert np.all(res.reach_time[res.success] <= 20.0)


def test_robust_law_on_random_contours() -> None:
    rng = np.random.default_rng(11)
    for _ in range(2):
        shape = random_shape(rng, n_harmonics=7)
        res = basin_study(shape, "robust", STARTS, rng)
        assert res.success_rate >= 0.999, res.summary()


def test_paper_law_has_traps_robust_has_none() -> None:
    """On the spiky star the printed law stalls in off-curve extrema of F (errata)."""
    shape = get_shape("spiky_star")
    paper = basin_study(shape, "paper", STARTS, np.random.default_rng(3))
    robust = basin_study(shape, "robust", STARTS, np.random.default_rng(3))
    assert paper.success_rate < 0.9
    assert robust.success_rate > paper.success_rate
    assert np.array_equal(paper.starts, robust.starts)


def test_starts_in_arena_and_validation() -> None:
    shape = get_shape("ellipse")
    xy = sample_starts(shape, 500, np.random.default_rng(0))
    assert xy.shape == (500, 2)
    assert np.all(np.abs(xy - shape.center) <= 3 * shape.size)
    with pytest.raises(ValueError):
        basin_study(shape, "magic", 10, np.random.default_rng(0))
    with pytest.raises(ValueError):
        basin_study(shape, "paper", 10, None)
    with pytest.raises(ValueError):
        sample_starts(shape, 0, np.random.default_rng(0))
    with pytest.raises(ValueError):
        basin_study(shape, "paper", np.full((3, 2), np.nan))


def test_cli_basin_json(tmp_path, capsys) -> None:
    from formation_env.cli import main

    rc = main(
        ["basin", "--shape", "ellipse", "--starts", "100", "--seed", "1", "--json",
         "--out", str(tmp_path)]
    )  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert {"shape", "law", "starts", "success_rate"} <= set(summary)
    assert summary["shape"] == "ellipse" and summary["law"] == "paper"
    assert summary["starts"] == 100 and summary["success_rate"] == 1.0
    assert (tmp_path / "basin_ellipse_paper.png").exists()
