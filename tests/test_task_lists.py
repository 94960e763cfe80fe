"""Every task list of the studies and the command line is a query of the task registry.

Why: hand-kept lists of task ids went stale whenever the registry gained a task (the
dynamic tasks were missing from the registration docs). These tests pin each list to its
query, show that a task added to the registry with its tags joins the lists, and that
the docstrings which tabulate the ids name every one.
"""

from __future__ import annotations

import pytest

from formation_env import registration
from formation_env.baselines import dynamic, sweep
from formation_env.cli.commands import evaluate as evaluate_cmd
from formation_env.task import registry
from formation_env.task.registry import TASKS, TaskSpec, kwarg_tags, tasks_with


def _ids(specs: tuple[TaskSpec, ...]) -> tuple[str, ...]:
    return tuple(t.gym_id or t.name for t in specs)


def _names(specs: tuple[TaskSpec, ...]) -> tuple[str, ...]:
    return tuple(t.name for t in specs)


def test_the_lists_are_the_registry_queries() -> None:
    assert evaluate_cmd.MAIN_TASKS == _ids(tasks_with("main", latest=True))
    assert sweep.ABLATION_TASKS == _names(tasks_with("ablation", latest=True))
    assert dynamic.DYNAMIC_TASKS == _names(tasks_with("dynamic", latest=True))
    # what the lists held when they were kept by hand
    # what the lists held when they were kept by hand, at the newest version (v2)
    assert evaluate_cmd.MAIN_TASKS == (
        "Ellipse5-v2",
        "Star6-v2",
        "Ellipse5Chain-v2",
        "Star6Chain-v2",
    )
    assert sweep.ABLATION_TASKS == ("ellipse5_v2", "star6_v2", "ellipse5chain_v2", "star6chain_v2")
    assert dynamic.DYNAMIC_TASKS == ("switch_v2", "moving_v2", "breathing_v2")


def test_the_benchmark_runs_the_static_star_and_every_dynamic_task() -> None:
    from benchmarks.bench_dynamic import TASKS as BENCH_TASKS

    assert BENCH_TASKS == ("star6_v1", *dynamic.DYNAMIC_TASKS)


def test_tags_read_off_the_keyword_arguments_match_the_tasks() -> None:
    for spec in TASKS.values():
        kw = spec.env_kwargs
        assert ("dynamic" in spec.tags) == (
            kw.get("schedule") is not None and not kw["schedule"].is_static
        ), spec.name
        assert ("static" in spec.tags) != ("dynamic" in spec.tags), spec.name
        assert ("chain" in spec.tags) == (kw.get("spacing") == "fixed"), spec.name
        assert ("even" in spec.tags) == (kw.get("spacing") == "even"), spec.name
        assert ("random_shape" in spec.tags) == (kw.get("shape_sampler") is not None), spec.name
        assert ("point" in spec.tags) == (kw.get("dynamics") == "point"), spec.name
        assert kwarg_tags(kw) <= spec.tags


def test_query_filters_by_tags_and_version() -> None:
    assert tasks_with() == tuple(TASKS.values())
    assert _names(tasks_with("point")) == ("single_point", "ellipse5_point", "star6_point")
    assert _names(tasks_with("chain", "main")) == (
        "ellipse5chain_v1", "star6chain_v1", "ellipse5chain_v2", "star6chain_v2"
    )  # fmt: skip
    assert all(t.version == 0 for t in tasks_with(version=0))
    assert registry.list_tasks(1, "random_shape") == ["randomshape_v1"]
    assert tasks_with("no such tag") == ()


def test_a_task_added_with_tags_joins_the_derived_lists() -> None:
    star6 = TASKS["star6_v1"]
    extra = TaskSpec(
        "hexagon8_v1", dict(star6.env_kwargs), "8 on the star", "Hexagon8-v1", {"main"}
    )
    specs = (*TASKS.values(), extra)
    assert evaluate_cmd.main_tasks(specs)[-1] == "Hexagon8-v1"
    assert "hexagon8_v1" not in sweep.ablation_tasks(specs)  # not tagged ablation
    spin = TaskSpec(
        "spin_v1", dict(TASKS["moving_v1"].env_kwargs), "a moving star", "Spin-v1"
    )  # dynamic from its schedule alone: no tag given
    assert dynamic.dynamic_tasks((*specs, spin))[-1] == "spin_v1"


def test_a_new_version_replaces_the_old_one_in_the_studies() -> None:
    """Adding ``Star6-v3`` tagged ``main`` is all it takes: the tables move to it."""
    star6 = TASKS["star6_v2"]
    v3 = TaskSpec("star6_v3", dict(star6.env_kwargs), "v3", "Star6-v3", {"main", "ablation"})
    assert v3.version == 3 and v3.family == star6.family == "Star6"
    specs = (*TASKS.values(), v3)
    main = evaluate_cmd.main_tasks(specs)
    assert "Star6-v3" in main and "Star6-v2" not in main
    assert "Ellipse5-v2" in main  # a family without a v3 keeps its v2
    assert sweep.ablation_tasks(specs) == (
        "ellipse5_v2", "ellipse5chain_v2", "star6chain_v2", "star6_v3"
    )  # fmt: skip
    assert "Star6-v2" in _ids(tasks_with("main", specs=specs))  # without latest: all


def test_the_query_reads_the_registry_at_call_time(monkeypatch: pytest.MonkeyPatch) -> None:
    extra = TaskSpec("ring7_v1", dict(TASKS["star6_v1"].env_kwargs), "", "Ring7-v1", {"ablation"})
    monkeypatch.setattr(registry, "_SPECS", (*registry._SPECS, extra))
    assert sweep.ablation_tasks()[-1] == "ring7_v1"
    assert evaluate_cmd.main_tasks() == evaluate_cmd.MAIN_TASKS


def test_given_tags_accept_a_string_or_any_iterable() -> None:
    one = TaskSpec("a", {}, "", None, "main")  # type: ignore[arg-type]
    many = TaskSpec("b", {}, "", None, ["main", "ablation"])  # type: ignore[arg-type]
    assert "main" in one.tags and "m" not in one.tags
    assert {"main", "ablation"} <= many.tags
    assert isinstance(many.tags, frozenset)


@pytest.mark.parametrize("spec", list(TASKS.values()), ids=lambda t: t.name)
def test_every_task_is_in_the_registry_table(spec: TaskSpec) -> None:
    doc = registry.__doc__ or ""
    assert f"``{spec.name}``" in doc
    if spec.gym_id is not None:
        assert f"``{spec.gym_id}``" in doc


@pytest.mark.parametrize(
    "spec", [t for t in TASKS.values() if t.gym_id], ids=lambda t: str(t.gym_id)
)
def test_every_id_is_in_the_registration_table(spec: TaskSpec) -> None:
    assert spec.gym_id is not None
    assert spec.gym_id in (registration.__doc__ or "")
    assert spec.full_id in registration.GYM_IDS
