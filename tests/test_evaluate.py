"""The evaluation harness: determinism, backends, the reproduction check and the CLI."""

from __future__ import annotations

import json
import os

import pytest

from formation_env.baselines import ZeroPolicy, compare, evaluate, make_env, resolve_task
from formation_env.baselines.evaluate import METRICS, resolve_seeds
from formation_env.baselines.paper import SCENARIOS
from formation_env.baselines.reproduce import compare_with_direct
from formation_env.baselines.tasks import task_stem
from formation_env.cli import main

SHORT = {"max_cycles": 60}


@pytest.mark.parametrize("policy", ["random", "robust"])
def test_same_seed_gives_identical_records(policy):
    a = evaluate(policy, "star6", seeds=[5], **SHORT)
    b = evaluate(policy, "star6", seeds=[5], **SHORT)
    assert a.episodes == b.episodes
    assert a.episodes[0]["seed"] == 5 and a.episodes[0]["steps"] == 60


@pytest.mark.parametrize("policy", ["analytic", "random"])
def test_batched_backend_gives_the_records_of_the_env_backend(policy):
    seeds = [0, 3]
    env = evaluate(policy, "ellipse5", seeds, backend="env", **SHORT)
    batch = evaluate(policy, "ellipse5", seeds, backend="batch", **SHORT)
    assert env.backend == "env" and batch.backend == "batch"
    assert env.episodes == batch.episodes


def test_result_summary_has_the_promised_keys():
    res = evaluate("zero", "ellipse5", seeds=2, episodes=2, **SHORT)
    for key in (
        "success_rate",
        "final_mean_distance",
        "final_max_distance",
        "saturated_spring_error",
        "min_pair_distance",
        "collisions",
        "time_to_formation",
        "mean_return",
    ):
        assert key in res.summary
    assert [e["seed"] for e in res.episodes] == [2, 3]
    assert res.summary["success_rate"] == 0.0  # robots stay in the spawn box
    assert res.traces["mean_distance"].shape == (2, 61)
    assert res.trajectory.shape == (61, 5, 3)
    json.dumps(res.to_dict())  # JSON-able (None for undefined values)


def test_factories_instances_and_single_robot():
    res = evaluate(lambda env: ZeroPolicy(env), "single", seeds=[0], **SHORT)
    ep = res.episodes[0]
    assert ep["min_pair_distance"] is None and ep["spacing_cv"] is None  # N = 1: no pair
    assert ep["collisions"] == 0 and ep["saturated_spring_error"] is None  # never on the curve
    inst = evaluate(ZeroPolicy(make_env(resolve_task("single")[1])), "single", [0], **SHORT)
    assert inst.episodes == res.episodes  # an instance is used as it is
    with pytest.raises(ValueError, match="another task"):
        evaluate(ZeroPolicy(make_env(resolve_task("star6")[1])), "single", [0], **SHORT)
    cls = evaluate(ZeroPolicy, "single", [0], **SHORT)  # a class is a factory
    assert cls.episodes == res.episodes
    res2 = compare(["zero", "random"], "single", seeds=[0, 1], **SHORT)
    assert list(res2) == ["zero", "random"]
    assert res2["zero"].seeds == res2["random"].seeds == [0, 1]


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        evaluate("nope", "star6", seeds=[0])
    with pytest.raises(ValueError, match="unknown task 'nope'.*star6"):
        evaluate("zero", "nope", seeds=[0])
    with pytest.raises(ValueError, match="unknown backend"):
        evaluate("zero", "star6", seeds=[0], backend="gpu")
    with pytest.raises(ValueError, match="repeat"):
        resolve_seeds([1, 1], None)
    with pytest.raises(ValueError, match="episodes"):
        resolve_seeds(None, 0)
    assert resolve_seeds(10, 3) == [10, 11, 12]


def test_policy_in_the_env_reproduces_the_direct_simulation():
    """Scenarios 2 (5 point robots, ellipse) and 5 (5 unicycles): same final distances."""
    recs = compare_with_direct([SCENARIOS[1], SCENARIOS[4]], mode="paper", t_end=12.0)
    for r in recs:
        assert r["within_tolerance"], r
        assert r["max_position_gap"] < 1e-3  # float32 observations: ~1e-7 per step
        assert r["rel_diff_max"] <= 0.10


def test_cli_writes_table_json_csv_and_figures(tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(
        [
            "evaluate",
            "--policy",
            "zero,random",
            "--policy",
            "analytic",
            "--task",
            "ellipse5",
            "--n-robots",
            "3",
            "--max-cycles",
            "30",
            "--episodes",
            "2",
            "--seed",
            "4",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    (task,) = summary
    # tasks are labelled by their id, former policy names by their current name
    assert task.startswith("Ellipse5-v0") and list(summary[task]) == ["zero", "random", "paper"]
    assert summary[task]["zero"]["n_episodes"] == 2
    for name in (
        "eval_results.json",
        "eval_episodes.csv",
        "eval_summary.csv",
        f"eval_{task_stem(task)}_trajectories.png",
        f"eval_{task_stem(task)}_curves.png",
    ):
        assert (out / name).exists(), os.listdir(out)
    doc = json.loads((out / "eval_results.json").read_text())
    eps = doc["results"][task]["random"]["episodes"]
    assert [e["seed"] for e in eps] == [4, 5] and set(METRICS) <= set(eps[0])
    rows = (out / "eval_episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 2


def test_cli_table_output(tmp_path, capsys):
    rc = main(
        ["evaluate", "--policy", "zero", "--task", "single", "--max-cycles", "10", "--episodes",
         "1", "--out", str(tmp_path), "--no-figures"]
    )  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert "success" in text and "SingleRobot-v0" in text and "zero" in text


def test_cli_rejects_bad_options(tmp_path, capsys):
    assert main(["evaluate", "--policy", "greedy", "--out", str(tmp_path)]) == 2
    assert "unknown policy 'greedy'" in capsys.readouterr().err
    assert main(["evaluate", "--task", "nope", "--out", str(tmp_path)]) == 2
    assert "known tasks" in capsys.readouterr().err
    assert main(["evaluate", "--main", "--policy", "random"]) == 2
    assert "--main runs exactly" in capsys.readouterr().err


def test_video_of_one_episode(tmp_path):
    pytest.importorskip("pygame")
    pytest.importorskip("PIL")
    from formation_env.baselines.report import save_episode_gif
    from formation_env.baselines.tasks import resolve_task

    path = tmp_path / "ep.gif"
    n = save_episode_gif("robust", resolve_task("ellipse5", max_cycles=12)[1], 0, str(path))
    assert n == 1 + 12 // 4 and path.stat().st_size > 0


def test_results_markdown_reports_targets_and_failures():
    from formation_env.baselines.report import format_table, results_markdown

    res = compare(["zero", "random"], "ellipse5", seeds=[0, 1], **SHORT)
    text = results_markdown(
        {"ellipse5": res}, {"ellipse5": ["figures/x.png"]}, "cmd", targets={"zero": 0.95}
    )
    assert "`zero` 0/2" in text and "**not met** (ellipse5 0 %)" in text
    assert "not on the curve at the end (seeds 0, 1)" in text
    assert "![ellipse5](figures/x.png)" in text
    table = format_table({"ellipse5": res}, markdown=True)
    assert table.count("\n") == 4 and "0.00 [0.00, 0.66]" in table  # Wilson for 0 of 2


def test_cli_main_validates_before_running(capsys):
    assert main(["evaluate", "--main", "--episodes", "0"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"confidence": 2.0}, "confidence"),
        ({"seeds": [1.7, 2.2]}, "integers"),
        ({"seeds": ["3"]}, "integers"),
    ],
)
def test_evaluate_rejects_bad_parameters(kwargs: dict, match: str) -> None:
    from formation_env.baselines import evaluate

    kwargs = {"seeds": [0], **kwargs}
    with pytest.raises(ValueError, match=match):
        evaluate("zero", "ellipse5", max_cycles=5, **kwargs)


def test_summarize_needs_episodes() -> None:
    from formation_env.baselines.evaluate import summarize

    with pytest.raises(ValueError, match="no episodes"):
        summarize([])
