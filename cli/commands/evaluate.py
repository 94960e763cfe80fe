"""``formation-env evaluate``: compare policies on the same tasks and seeds.

Examples::

    formation-env evaluate --policy reference,paper,random --task Ellipse5-v2 --episodes 20
    formation-env evaluate --policy reference --task Star6-v2 --n-robots 8 --seed 100 --json
    formation-env evaluate --policy ppo:runs/ppo/model.zip --policy paper --task Star6-v0
    formation-env evaluate --main         # the README's main job (results.md and figures)
    formation-env evaluate --main --docs  # the same, regenerating docs/results.md

Writes into ``--out`` (default: a new ``runs/evaluate-<time>``; an ``--out`` that holds an
earlier run is refused without ``--force``): ``eval_results.json`` (summaries and every
episode record), ``eval_episodes.csv``, ``eval_summary.csv``, and per task
``eval_<task>_trajectories.png`` (one episode per policy) and ``eval_<task>_curves.png``
(distance and spacing error over time); ``--video`` adds ``eval_<task>_<policy>.gif``;
``--main`` adds ``results.md``. ``--main --docs`` writes the repository's own
``docs/results.md`` and its figures in ``docs/figures`` instead (source checkout only).
The files of one run are staged and moved in together, so an interrupted run leaves
nothing half written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from formation_env.cli.commands._io import (
    TRAIN_HINT,
    CommandError,
    ResultSet,
    add_output_arguments,
    add_ray_arguments,
    preflight_policies,
    require_memory,
    require_names,
    resolve_out,
)
from formation_env.task.registry import TaskSpec, tasks_with

__all__ = [
    "add_parser",
    "run",
    "main_tasks",
    "MAIN_POLICIES",
    "MAIN_PPO",
    "MAIN_TASKS",
    "MAIN_EPISODES",
    "MAIN_TARGETS",
    "ray_size_note",
]


def _shipped_ppo(task: str) -> list[str]:
    """The task's shipped PPO spec, if the training extra is installed (else nothing)."""
    spec = MAIN_PPO.get(task)
    if spec is None:
        return []
    try:
        import stable_baselines3  # noqa: F401

        from formation_env.training.policy import PPOPolicy  # noqa: F401
    except ImportError:
        print(f"note: {spec} skipped (to compare PPO: {TRAIN_HINT})", file=sys.stderr)
        return []
    return [spec]


#: what ``--main`` runs
MAIN_POLICIES: tuple[str, ...] = ("reference", "paper", "random")


def main_tasks(specs: Iterable[TaskSpec] | None = None) -> tuple[str, ...]:
    """The ids of the main results table's tasks: the registry's ``main`` tasks, newest
    version of each (``specs``: another task list than the registry's, for a test).

    Why a query: a hand-kept list went stale whenever the registry gained a task.
    """
    return tuple(t.gym_id or t.name for t in tasks_with("main", latest=True, specs=specs))


#: the tasks ``--main`` runs, by id (:func:`main_tasks`)
MAIN_TASKS: tuple[str, ...] = main_tasks()
#: what a plain ``evaluate`` runs: the reference policy on the current star task
DEFAULT_POLICY = "reference"
DEFAULT_TASK = "Star6-v2"
MAIN_EPISODES: int = 50
#: the shipped PPO checkpoint of each main task, compared too when the training extra is
#: installed: the median training seed of the default recipe on the task's own reward
#: (``docs/training.md``); the chains have none that forms
MAIN_PPO: dict[str, str] = {"Ellipse5-v2": "ppo:ellipse5_v2", "Star6-v2": "ppo:star6_v2"}
#: the acceptance checked in the report: success rate of a policy on every task
MAIN_TARGETS: dict[str, float] = {"reference": 0.99}
#: the results page of ``--main``: in the output folder beside the figures, or with
#: ``--docs`` in the checkout's docs/ (figures in docs/figures)
_MAIN_RESULTS = "results.md"
#: the file that marks an earlier run in an output folder
_MARKER = "eval_results.json"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``evaluate`` subcommand."""
    from formation_env.baselines.tasks import TASKS

    p = subparsers.add_parser(
        "evaluate",
        help="compare policies on the same seeds: table, JSON/CSV, figures",
        description="Run every policy on the same tasks and episode seeds (S, S+1, ...) and "
        "report success rate, time to formation, spacing error, distances, clearance, "
        "effort and return with 95 % confidence intervals.",
    )
    p.add_argument(
        "--policy",
        action="append",
        metavar="SPEC",
        help="reference (the paper's controller with the robust phase-1 law and the ring "
        "law), paper (the paper's own phase-1 law), random, zero, ppo:PATH or rllib:PATH; "
        f"repeatable or comma-separated (default: {DEFAULT_POLICY})",
    )
    ids = [t.gym_id for t in TASKS.values() if t.gym_id]
    p.add_argument(
        "--task",
        action="append",
        metavar="ID",
        help=f"task id: {', '.join(ids)} (or its name, e.g. star6_v1); repeatable or "
        f"comma-separated (default: {DEFAULT_TASK})",
    )
    p.add_argument("--shape", metavar="NAME_OR_FILE", help="override the task's shape")
    p.add_argument("--n-robots", type=int, metavar="N", help="override the swarm size")
    p.add_argument("--dynamics", choices=("unicycle", "point"), help="override the robot model")
    p.add_argument("--max-cycles", type=int, metavar="T", help="override the episode length")
    p.add_argument(
        "--safety-filter",
        choices=("barrier",),
        help="pass every action through the barrier safety filter (formation_env.safety); "
        "the table gains the filter's intervention rate",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help=f"episodes per task (default 20; --main: {MAIN_EPISODES})",
    )
    p.add_argument("--seed", type=int, default=0, help="first episode seed S (default 0)")
    add_output_arguments(p, "every file", docs="docs/results.md and docs/figures (with --main)")
    p.add_argument("--json", action="store_true", help="print the summaries as JSON to stdout")
    p.add_argument("--video", action="store_true", help="also write a GIF of the first episode")
    p.add_argument(
        "--backend",
        choices=("auto", "env", "batch", "ray"),
        default="auto",
        help="env: one ParallelEnv episode after another; batch: all seeds in the batched core "
        "(same records, faster); auto: batch where the policy supports it; ray: the seeds "
        "split over Ray tasks (each auto; same records; needs the rllib extra)",
    )
    add_ray_arguments(p)
    p.add_argument(
        "--reproduce",
        action="store_true",
        help="also compare the policy in the env with the direct simulation of the paper's "
        "six scenarios (always done by --main)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument(
        "--main",
        action="store_true",
        help=f"the main job: {', '.join(MAIN_POLICIES)} on {', '.join(MAIN_TASKS)}, "
        f"{MAIN_EPISODES} seeds each; writes {_MAIN_RESULTS} and the figures",
    )
    p.set_defaults(func=run)


#: bytes one robot's recording takes per step in the harness (float64 pose 3, curve
#: distance 1, action 2, reward 1, gap error 1, and the formed flag)
_BYTES_PER_ROBOT_STEP = (3 + 1 + 2 + 1 + 1) * 8 + 1


def _check_shape_override(shape: str | None, tasks: list[tuple[str, dict[str, Any]]]) -> None:
    """Refuse ``--shape`` on a task whose target is not one fixed shape.

    Why: a schedule (``switch_v1`` ...) or a shape sampler (``random`` ...) decides the
    target itself and the env ignores ``shape``; the run would follow the task's own
    targets while the results are labelled with the shape that was asked for.
    """
    if shape is None:
        return
    for label, kwargs in tasks:
        if kwargs.get("schedule") is not None:
            names = " -> ".join(str(n) for n in getattr(kwargs["schedule"], "shapes", ()))
            raise CommandError(
                f"--shape {shape!r} cannot apply to {label.split('[')[0]}: its target follows "
                f"a schedule ({names or 'its own shapes'}); drop --shape or pick a task with "
                "a fixed shape"
            )
        if kwargs.get("shape_sampler") is not None:
            raise CommandError(
                f"--shape {shape!r} cannot apply to {label.split('[')[0]}: it draws a new "
                "random shape every episode; drop --shape or pick a task with a fixed shape"
            )


def _check_distinct(option: str, given: list[str], labels: list[str]) -> None:
    """Refuse two names that are the same entry of the results.

    Why: results are keyed by label, so ``star6,Star6-v0``, ``analytic,paper`` or two
    ``ppo:.../final.zip`` from different runs would run twice and keep only the last row.
    """
    seen: dict[str, str] = {}
    for name, label in zip(given, labels):
        if label in seen:
            raise CommandError(
                f"{option} {seen[label]!r} and {name!r} both give the results row {label!r}: "
                "give each once (two checkpoints need different file names)"
            )
        seen[label] = name


def _check_memory(tasks: list[tuple[str, dict[str, Any]]], episodes: int) -> None:
    """Refuse a run whose recorded episodes would not fit in memory, before any rollout.

    The harness keeps every step of every episode (the curves and metrics need them), so
    ``--episodes`` and ``--max-cycles`` size an allocation that is known up front.
    """
    from formation_env.config import TaskConfig

    for label, kwargs in tasks:
        config = TaskConfig.from_kwargs(**kwargs)
        steps, robots = int(config.max_cycles) + 1, int(config.n_robots)
        need = episodes * steps * robots * _BYTES_PER_ROBOT_STEP
        require_memory(
            need,
            f"{label}: {episodes} episodes x {steps} steps x {robots} robots x "
            f"{_BYTES_PER_ROBOT_STEP} B of recordings",
            "use fewer --episodes or a shorter --max-cycles",
        )


def _plan(
    args: argparse.Namespace,
) -> tuple[list[str], list[tuple[str, dict[str, Any]]], int, Path, bool]:
    """Validate the options before any rollout.

    Returns:
        ``(policy specs, [(task label, env kwargs)], episodes, out, docs)``: ``docs`` when
        ``--main --docs`` regenerates the checkout's docs (``out`` is then ``docs/``,
        figures going to ``docs/figures``).
    """
    from formation_env.baselines.specs import policy_factory, policy_label, split_policy_specs
    from formation_env.baselines.tasks import resolve_task

    if args.main:
        given = [
            flag
            for flag, v in (
                ("--policy", args.policy),
                ("--task", args.task),
                ("--shape", args.shape),
                ("--n-robots", args.n_robots),
                ("--dynamics", args.dynamics),
                ("--max-cycles", args.max_cycles),
                ("--safety-filter", args.safety_filter),
            )
            if v is not None
        ]
        if given:
            raise ValueError(
                f"--main runs exactly {', '.join(MAIN_POLICIES)} on {', '.join(MAIN_TASKS)}; "
                f"drop {', '.join(given)} (or leave out --main)"
            )
        specs = list(MAIN_POLICIES)
        task_names = list(MAIN_TASKS)
        episodes = MAIN_EPISODES if args.episodes is None else args.episodes
    else:
        try:
            specs = split_policy_specs(args.policy) or [DEFAULT_POLICY]
        except ValueError as exc:  # an empty name: say which flag
            raise CommandError(f"--policy: {exc}") from None
        task_names = require_names("--task", args.task) or [DEFAULT_TASK]
        episodes = 20 if args.episodes is None else args.episodes
    if getattr(args, "docs", False) and not args.main:
        raise CommandError("--docs regenerates the main job's results page: give --main with it")
    marker = os.path.join("figures", _MARKER) if getattr(args, "docs", False) else _MARKER
    out, docs = resolve_out("evaluate", args, [marker], docs_subdir=None)
    if episodes < 1:
        raise CommandError(f"--episodes must be >= 1, got {episodes}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.n_robots is not None and args.n_robots < 1:
        raise ValueError(f"--n-robots must be >= 1, got {args.n_robots}")
    for s in specs:
        policy_factory(s)  # unknown names fail now, listing the known ones
    overrides = {
        "shape": args.shape,
        "n_robots": args.n_robots,
        "dynamics": args.dynamics,
        "max_cycles": args.max_cycles,
        "safety_filter": args.safety_filter,
    }
    _check_distinct("--policy", specs, [policy_label(s) for s in specs])
    tasks = [resolve_task(name, **overrides) for name in task_names]
    _check_distinct("--task", task_names, [label for label, _ in tasks])
    _check_shape_override(args.shape, tasks)
    if args.shape is not None:
        from formation_env.shapes import load_shape

        load_shape(args.shape)  # a bad name or file fails before any rollout
    _check_memory(tasks, episodes)
    preflight_policies(specs, "formation-env evaluate")
    _check_ray_options(args)
    return specs, tasks, episodes, out, docs


def _check_ray_options(args: argparse.Namespace) -> None:
    """``--workers``/``--address`` belong to ``--backend ray``, which needs Ray installed."""
    workers, address = getattr(args, "workers", None), getattr(args, "address", None)
    if args.backend != "ray":
        if workers is not None or address is not None:
            raise CommandError("--workers and --address need --backend ray")
        return
    if workers is not None and workers < 1:
        raise CommandError(f"--workers must be >= 1, got {workers}")
    from formation_env.ray_backend import import_ray

    import_ray()  # missing extra: one line naming it, before any rollout


def ray_size_note(
    plan: list[tuple[str, dict[str, Any], list[str]]], episodes: int, joined: bool
) -> str | None:
    """The note for a ``--backend ray`` run too small for Ray to pay (None: large enough).

    The work is episode-steps, summed over the tasks: policies x seeds x the task's steps
    (:mod:`formation_env.ray_breakeven` has the measured break-even).
    """
    from formation_env.config import TaskConfig
    from formation_env.ray_breakeven import ray_note

    steps = [TaskConfig.from_kwargs(**kwargs).max_cycles for _, kwargs, _ in plan]
    policies = [len(specs) for _, _, specs in plan]
    work = sum(p * episodes * s for p, s in zip(policies, steps))
    if len(set(steps)) == 1 and len(set(policies)) == 1:
        parts = [f"{policies[0]} policies"] if policies[0] > 1 else []
        parts += [f"{len(plan)} tasks"] if len(plan) > 1 else []
        described = " x ".join([*parts, f"{episodes:,} seeds", f"{steps[0]:,} steps"])
    else:
        described = f"{episodes:,} seeds of {sum(policies)} policy-task runs"
    return ray_note("evaluate", work, described, joined=joined)


def run(args: argparse.Namespace) -> int:
    """Run the evaluation; 0 on success, 2 on bad options (one line on stderr)."""
    specs, tasks, episodes, out, docs = _plan(args)
    if args.main:
        preflight_policies(
            [MAIN_PPO[label] for label, _ in tasks if label in MAIN_PPO and _has_training()],
            "formation-env evaluate",
        )
    from formation_env._progress import progress_bar
    from formation_env.baselines.evaluate import compare
    from formation_env.baselines.report import (
        file_stem,
        plot_curves,
        plot_trajectories,
        results_markdown,
        save_episode_gif,
        summary_table,
        write_csv,
        write_json,
    )
    from formation_env.baselines.tasks import task_stem

    log = sys.stderr if args.json else sys.stdout
    t0 = time.perf_counter()
    seeds = list(range(args.seed, args.seed + episodes))
    results: dict[str, dict[str, Any]] = {}
    plan = [
        (label, kwargs, specs + (_shipped_ppo(label) if args.main else []))
        for label, kwargs in tasks
    ]
    runs = sum(len(task_specs) for _, _, task_specs in plan)
    if args.backend == "ray":
        note = ray_size_note(plan, episodes, joined=args.address is not None)
        if note:
            print(note, file=sys.stderr)
    overall = progress_bar(
        total=runs + (1 if args.main or args.reproduce else 0), desc="evaluate", unit="run"
    )
    for label, kwargs, task_specs in plan:
        if args.backend == "ray":
            from formation_env.baselines.distributed import compare_ray

            results[label] = compare_ray(
                task_specs,
                kwargs,
                seeds,
                workers=args.workers,
                address=args.address,
                task_label=label,
            )
            overall.update(len(task_specs))
        else:
            results[label] = {}
            for spec in task_specs:  # compare(), one policy at a time for the progress bar
                overall.set_postfix_str(f"{label} {spec}", refresh=True)
                res = compare([spec], kwargs, seeds, backend=args.backend, progress=True,
                              task_label=label)  # fmt: skip
                results[label].update(res)
                overall.update(1)
    reproduction = None
    repro_records = None
    if args.main or args.reproduce:
        from formation_env.baselines.reproduce import compare_with_direct, reproduction_markdown

        overall.set_postfix_str("env vs direct simulation", refresh=True)
        repro_records = compare_with_direct(progress=True)
        reproduction = reproduction_markdown(repro_records)
        overall.update(1)
    overall.close()
    wall = time.perf_counter() - t0

    fig_dir = "figures" if docs else ""  # folder of the data and figures, relative to out
    with ResultSet(out) as rs:
        write_json(
            results,
            rs.path(os.path.join(fig_dir, "eval_results.json")),
            {"reproduction": repro_records} if repro_records else None,
        )
        write_csv(
            results,
            rs.path(os.path.join(fig_dir, "eval_episodes.csv")),
            rs.path(os.path.join(fig_dir, "eval_summary.csv")),
        )
        figures: dict[str, list[str]] = {}
        if not args.no_figures:
            for label, by_policy in results.items():
                stem = task_stem(label)
                traj = os.path.join(fig_dir, f"eval_{stem}_trajectories.png")
                curves = os.path.join(fig_dir, f"eval_{stem}_curves.png")
                plot_trajectories(
                    by_policy, rs.path(traj), f"{label}: seed {seeds[0]}, every policy"
                )
                plot_curves(
                    by_policy,
                    rs.path(curves),
                    f"{label}: median and 25-75 % band over {episodes} episodes",
                )
                figures[label] = [traj, curves]
        if args.video:
            for (label, kwargs), by_policy in zip(tasks, results.values()):
                for spec, pol in zip(specs, by_policy):
                    gif = os.path.join(fig_dir, f"eval_{task_stem(label)}_{file_stem(pol)}.gif")
                    save_episode_gif(spec, kwargs, seeds[0], rs.path(gif))
        if args.main:
            command = "formation-env evaluate --main" + (" --docs" if docs else "")
            if args.episodes is not None:
                command += f" --episodes {episodes}"
            if args.seed:
                command += f" --seed {args.seed}"
            text = results_markdown(
                results, figures, command, reproduction, wall_time=wall, targets=MAIN_TARGETS
            )
            with open(rs.path(_MAIN_RESULTS), "w", encoding="utf-8") as fh:
                fh.write(text)
        written = rs.commit()

    if args.json:
        summary = {
            t: {p: r.to_dict()["summary"] for p, r in bp.items()} for t, bp in results.items()
        }
        print(json.dumps(summary, indent=2))
    else:
        print(summary_table(results), file=log)
        if reproduction:
            print("env vs direct simulation (paper scenarios):", file=log)
            print(reproduction, file=log)
    print("wrote: " + ", ".join(written), file=sys.stderr if args.json else log)
    print(f"wall time: {wall:.1f} s", file=sys.stderr if args.json else log)
    return 0


def _has_training() -> bool:
    try:
        import stable_baselines3  # noqa: F401

        from formation_env.training.policy import PPOPolicy  # noqa: F401
    except ImportError:
        return False
    return True
