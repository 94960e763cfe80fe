"""Every named task, in one registry: the Gymnasium ids, the PettingZoo ids, the evaluation
and the training task names are all derived from :data:`TASKS`.

A task is a set of keyword arguments of the environments (:class:`formation_env.config.
TaskConfig`) with a name. Version suffixes follow Gymnasium: an id's version changes when
the meaning of its task changes. The v0 tasks are the previous benchmark (success = reach
the curve; spacing reported but not required) and stay as they were; the v1 tasks are
formations: the right shape *and* the right spacing (:mod:`formation_env.task.success`).

| name | id | shape | N | spacing | dynamics | max_cycles |
| --- | --- | --- | --- | --- | --- | --- |
| ``formation`` | ``Formation-v0`` | star | 6 | — | unicycle | 800 |
| ``single`` | ``SingleRobot-v0`` | star, from (2.5, −2) | 1 | — | unicycle | 800 |
| ``ellipse5`` | ``Ellipse5-v0`` | ellipse | 5 | — | unicycle | 800 |
| ``star6`` | ``Star6-v0`` | star | 6 | — | unicycle | 800 |
| ``random`` | ``RandomShape-v0`` | random 7-harmonic | 5 | — | unicycle | 800 |
| ``single_point``, ``ellipse5_point``, ``star6_point`` | | as above | | — | point | 800 |
| ``formation_v1`` | ``Formation-v1`` | star | 6 | even | unicycle | 1200 |
| ``ellipse5_v1`` | ``Ellipse5-v1`` | ellipse | 5 | even | unicycle | 1200 |
| ``star6_v1`` | ``Star6-v1`` | star | 6 | even | unicycle | 1200 |
| ``ellipse5chain_v1`` | ``Ellipse5Chain-v1`` | ellipse | 5 | fixed, d_des = 0.1 | unicycle | 1200 |
| ``star6chain_v1`` | ``Star6Chain-v1`` | star | 6 | fixed, d_des = 0.1 | unicycle | 1200 |
| ``randomshape_v1`` | ``RandomShape-v1`` | random 7-harmonic | 5 | even | unicycle | 1200 |
| ``star24_v1`` | ``Star24-v1`` | star | 24 | even | unicycle | 2400 |
| ``switch_v1`` | ``Switch-v1`` | ellipse → star → heart, every 20 s | 6 | even | unicycle | 1200 |
| ``moving_v1`` | ``Moving-v1`` | star on a path, 0.3 u/s, 0.1 rad/s | 6 | even | unicycle | 1200 |
| ``breathing_v1`` | ``Breathing-v1`` | star, scale 0.7 ↔ 1.3 (30 s) | 6 | even | unicycle | 1200 |
| ``formation_v2``, ``ellipse5_v2``, ``star6_v2``, ``ellipse5chain_v2``, ``star6chain_v2``, ``randomshape_v2``, ``star24_v2``, ``switch_v2``, ``moving_v2``, ``breathing_v2`` | ``Formation-v2``, ``Ellipse5-v2``, ``Star6-v2``, ``Ellipse5Chain-v2``, ``Star6Chain-v2``, ``RandomShape-v2``, ``Star24-v2``, ``Switch-v2``, ``Moving-v2``, ``Breathing-v2`` | as the v1 task | | | | the length model's |

The v2 tasks (:func:`_v2_twin` of each v1 task) are the same formations with the reward
that learns (:data:`V2_DEFAULTS`) and, on one curve, the episode length of the length
model (:func:`formation_env.config.task_max_cycles`: 700 steps for ``Star6-v2``, 600 for
``Ellipse5-v2``, 1000 for ``Ellipse5Chain-v2`` and ``Star24-v2``, 1200 for
``Star6Chain-v2``; 1200 with a random shape or a schedule). They are the default ids.

The dynamic tasks are dynamic formations (:mod:`formation_env.task.schedule`): the target
switches shape, or its frame moves, turns and scales, over the episode.

Every task list of the studies and the command line is a query of the registry
(:func:`tasks_with`), so that a task added here with its tags joins them. A spec's tags
(:attr:`TaskSpec.tags`) are the ones it is given plus those read off its keyword arguments:

| tag | meaning | given or read |
| --- | --- | --- |
| ``main`` | a task of the main results table (``formation-env evaluate --main``) | given |
| ``ablation`` | a task of the reference policy's ablation (:mod:`formation_env.baselines.sweep`) | given |
| ``dynamic`` / ``static`` | the target changes during an episode (a non-static ``schedule``) / not | read |
| ``random_shape`` | a new random shape every episode (a ``shape_sampler``) | read |
| ``even`` / ``chain`` | ``spacing="even"`` / ``spacing="fixed"`` (v0 tasks have neither) | read |
| ``unicycle`` / ``point`` | the robot model (``dynamics``) | read |

``main`` and ``ablation`` both tag ``Ellipse5``, ``Star6``, ``Ellipse5Chain`` and
``Star6Chain`` (v1 and v2). A study takes the newest version of each task family
(``tasks_with(..., latest=True)``): the v2 ids.

The v1 tasks weight the rewards as distance 1, spacing 1 (the link error along the curve,
the quantity the success criterion bounds) and spring 0. Their episode lengths give the
reference policy time to form from the random spawns (measured in ``docs/results.md``).

:func:`get_task` accepts a name, an id (``"Star6-v1"``) or a namespaced id
(``"formation_env/Star6-v1"``), in any case, with or without ``-``/``_``.
"""  # noqa: E501 - markdown tables

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from formation_env.task.schedule import FormationSchedule, FrameMotion
from formation_env.task.task_config import (
    FORMATION_MAX_CYCLES,
    LEARNING_REWARD_WEIGHTS,
    V1_REWARD_WEIGHTS,
    TaskConfig,
)

__all__ = [
    "BREATHING_SCHEDULE",
    "MOVING_PATH",
    "MOVING_SCHEDULE",
    "SWITCH_SCHEDULE",
    "NAMESPACE",
    "TaskSpec",
    "TASKS",
    "V1_DEFAULTS",
    "V2_DEFAULTS",
    "get_task",
    "kwarg_tags",
    "list_tasks",
    "random_shape_sampler",
    "tasks_with",
]

#: the Gymnasium / PettingZoo namespace of every id
NAMESPACE = "formation_env"


def random_shape_sampler(rng: Any) -> Any:
    """A random 7-harmonic shape per episode, drawn from the env's ``np_random``: one of
    the prebuilt pool :func:`formation_env.shapes.pool.default_pool` (each shape and its
    closest-point grid are built once per process, not at every episode).

    A module-level function (not a lambda) so that envs using it pickle.
    """
    from formation_env.shapes.pool import sample_from_default_pool

    return sample_from_default_pool(rng)


#: what every v1 task sets on top of the environment defaults (pinned: the environment's
#: defaults for a formation task are the newest version's)
V1_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        "spacing": "even",
        "max_cycles": FORMATION_MAX_CYCLES,
        "reward_weights": dict(V1_REWARD_WEIGHTS),
    }
)
#: what every v2 task sets: the v1 task with the reward that learns
#: (:data:`formation_env.config.LEARNING_REWARD_WEIGHTS`) and the environment's default
#: episode length of the task
V2_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {"spacing": "even", "reward_weights": dict(LEARNING_REWARD_WEIGHTS)}
)


@dataclass(frozen=True)
class TaskSpec:
    """One named task.

    Attributes:
        name: the short name (``--task`` on the command line).
        env_kwargs: keyword arguments of every environment of this task.
        description: one line for tables and reports.
        gym_id: the Gymnasium id without namespace (``"Star6-v1"``), or ``None``.
        tags: the tags it is given (``{"main"}``); after construction also those read
            off ``env_kwargs`` (:func:`kwarg_tags`), so that a list of the studies
            (:func:`tasks_with`) picks a new task up from its tags alone.
    """

    name: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    gym_id: str | None = None
    tags: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        tags = {self.tags} if isinstance(self.tags, str) else set(self.tags)
        object.__setattr__(self, "tags", frozenset(tags) | kwarg_tags(self.env_kwargs))

    @property
    def full_id(self) -> str | None:
        """The namespaced id (``formation_env/Star6-v1``), or ``None``."""
        return None if self.gym_id is None else f"{NAMESPACE}/{self.gym_id}"

    @property
    def version(self) -> int:
        """The id's version (``Star6-v1`` -> 1); a task without an id: 0 for the
        reach-the-curve tasks, 1 for the formation tasks (with a spacing)."""
        if self.gym_id is not None:
            stem, sep, number = self.gym_id.rpartition("-v")
            if sep and number.isdigit():
                return int(number)
        return 0 if self.env_kwargs.get("spacing") is None else 1

    @property
    def family(self) -> str:
        """The id without its version (``Star6``), else the name: the versions of one
        task share it (``tasks_with(..., latest=True)`` keeps the newest of each)."""
        if self.gym_id is not None and "-v" in self.gym_id:
            return self.gym_id.rpartition("-v")[0]
        return self.gym_id or self.name


def kwarg_tags(env_kwargs: Mapping[str, Any]) -> frozenset[str]:
    """The tags that a task's keyword arguments imply (see the module docstring's table).

    Why read, not given: these are facts of the task (its robot model, its spacing, its
    target), so that a tag can never disagree with the environment it describes.
    """
    tags = set()
    schedule = env_kwargs.get("schedule")
    tags.add("static" if schedule is None or schedule.is_static else "dynamic")
    if env_kwargs.get("shape_sampler") is not None:
        tags.add("random_shape")
    spacing = env_kwargs.get("spacing")
    if spacing is not None:
        tags.add({"fixed": "chain"}.get(spacing, str(spacing)))
    tags.add(str(env_kwargs.get("dynamics", _DEFAULT_DYNAMICS)))
    return frozenset(tags)


_DEFAULT_DYNAMICS: str = TaskConfig.__dataclass_fields__["dynamics"].default


def _v1(**kwargs: Any) -> dict[str, Any]:
    out = dict(V1_DEFAULTS)
    out["reward_weights"] = dict(V1_DEFAULTS["reward_weights"])
    out.update(kwargs)
    return out


_SINGLE = {
    "shape": "star",
    "n_robots": 1,
    "dynamics": "unicycle",
    "spawn_positions": ((2.5, -2.0),),
}
_ELLIPSE = {"shape": "ellipse", "n_robots": 5, "dynamics": "unicycle"}
_STAR = {"shape": "star", "n_robots": 6, "dynamics": "unicycle"}
_RANDOM = {"n_robots": 5, "dynamics": "unicycle", "shape_sampler": random_shape_sampler}

#: Switch-v1: ellipse, then the star at 20 s, then the heart at 40 s
SWITCH_SCHEDULE = FormationSchedule.from_pairs("ellipse", ((20.0, "star"), (40.0, "heart")))
#: Moving-v1's closed path (a stadium around the origin, 9.2 units long: 31 s a lap)
MOVING_PATH: tuple[tuple[float, float], ...] = (
    (1.5, 0.0), (0.8, 0.9), (-0.8, 0.9), (-1.5, 0.0), (-0.8, -0.9), (0.8, -0.9)
)  # fmt: skip
#: Moving-v1: the star runs along MOVING_PATH at 0.3 units/s, turning at 0.1 rad/s
MOVING_SCHEDULE = FormationSchedule(
    shapes=("star",), motion=FrameMotion(waypoints=MOVING_PATH, speed=0.3, rotation_rate=0.1)
)
#: Breathing-v1: the star's scale oscillates between 0.7 and 1.3 with a period of 30 s
BREATHING_SCHEDULE = FormationSchedule(
    shapes=("star",), motion=FrameMotion(scale_range=(0.7, 1.3), scale_period=30.0)
)
_DYNAMIC = {"n_robots": 6, "dynamics": "unicycle"}
#: the tags of the main results table's tasks, which the ablation also runs
_MAIN = frozenset({"main", "ablation"})

_SPECS: tuple[TaskSpec, ...] = (
    # --- v0: reach the curve (the previous benchmark, unchanged)
    TaskSpec("formation", {}, "the env's defaults: 6 unicycles onto the star", "Formation-v0"),
    TaskSpec("single", _SINGLE, "1 unicycle from (2.5, -2) onto the star", "SingleRobot-v0"),
    TaskSpec("ellipse5", _ELLIPSE, "5 unicycles onto the ellipse", "Ellipse5-v0"),
    TaskSpec("star6", _STAR, "6 unicycles onto the 7-harmonic star", "Star6-v0"),
    TaskSpec("random", _RANDOM, "5 unicycles, a new random 7-harmonic shape", "RandomShape-v0"),
    TaskSpec("single_point", {**_SINGLE, "dynamics": "point"}, "1 point robot onto the star"),
    TaskSpec(
        "ellipse5_point", {**_ELLIPSE, "dynamics": "point"}, "5 point robots onto the ellipse"
    ),
    TaskSpec("star6_point", {**_STAR, "dynamics": "point"}, "6 point robots onto the star"),
    # --- v1: formations (shape and spacing)
    TaskSpec("formation_v1", _v1(), "6 unicycles evenly spread on the star", "Formation-v1"),
    TaskSpec(
        "ellipse5_v1",
        _v1(**_ELLIPSE),
        "5 unicycles evenly spread on the ellipse",
        "Ellipse5-v1",
        _MAIN,
    ),
    TaskSpec("star6_v1", _v1(**_STAR), "6 unicycles evenly spread on the star", "Star6-v1", _MAIN),
    TaskSpec(
        "ellipse5chain_v1",
        _v1(**_ELLIPSE, spacing="fixed"),
        "5 unicycles in a chain 0.1 apart on the ellipse",
        "Ellipse5Chain-v1",
        _MAIN,
    ),
    TaskSpec(
        "star6chain_v1",
        _v1(**_STAR, spacing="fixed"),
        "6 unicycles in a chain 0.1 apart on the star",
        "Star6Chain-v1",
        _MAIN,
    ),
    TaskSpec(
        "randomshape_v1",
        _v1(**_RANDOM),
        "5 unicycles evenly spread on a new random shape",
        "RandomShape-v1",
    ),
    TaskSpec(
        "star24_v1",
        _v1(shape="star", n_robots=24, dynamics="unicycle", max_cycles=2400),
        "24 unicycles evenly spread on the star",
        "Star24-v1",
    ),
    # --- v1 dynamic formations: the target switches, moves, turns and scales
    TaskSpec(
        "switch_v1",
        _v1(**_DYNAMIC, schedule=SWITCH_SCHEDULE),
        "6 unicycles re-forming ellipse -> star -> heart, a switch every 20 s",
        "Switch-v1",
    ),
    TaskSpec(
        "moving_v1",
        _v1(**_DYNAMIC, schedule=MOVING_SCHEDULE),
        "6 unicycles on a star gliding along a closed path (0.3 u/s) and turning (0.1 rad/s)",
        "Moving-v1",
    ),
    TaskSpec(
        "breathing_v1",
        _v1(**_DYNAMIC, schedule=BREATHING_SCHEDULE),
        "6 unicycles on a star whose scale breathes between 0.7 and 1.3",
        "Breathing-v1",
    ),
)


def _v2_twin(v1: TaskSpec) -> TaskSpec:
    """The v2 task of a v1 task: its shape, swarm, spacing and schedule, with the reward
    that learns and the default episode length of the task (``max_cycles`` dropped)."""
    assert v1.gym_id is not None and v1.name.endswith("_v1")
    kwargs = {k: v for k, v in v1.env_kwargs.items() if k not in ("reward_weights", "max_cycles")}
    kwargs.update(V2_DEFAULTS, spacing=v1.env_kwargs["spacing"])
    kwargs["reward_weights"] = dict(V2_DEFAULTS["reward_weights"])
    return TaskSpec(v1.name[:-3] + "_v2", kwargs, v1.description, v1.gym_id[:-3] + "-v2", v1.tags)


_SPECS = _SPECS + tuple(_v2_twin(t) for t in _SPECS if t.version == 1)

#: task name -> :class:`TaskSpec`
TASKS: Mapping[str, TaskSpec] = MappingProxyType({t.name: t for t in _SPECS})


def _key(text: str) -> str:
    return text.lower().replace("-", "").replace("_", "")


def _lookup() -> dict[str, TaskSpec]:
    out: dict[str, TaskSpec] = {}
    for t in _SPECS:
        out[_key(t.name)] = t
        if t.gym_id is not None:
            out[_key(t.gym_id)] = t
    for t in _SPECS:  # a v0 id without its version (``singlerobot``) names the v0 task
        if t.gym_id is not None and t.version == 0:
            out.setdefault(_key(t.gym_id.rsplit("-v", 1)[0]), t)
    return out


_LOOKUP = _lookup()


def tasks_with(
    *tags: str,
    version: int | None = None,
    latest: bool = False,
    specs: Iterable[TaskSpec] | None = None,
) -> tuple[TaskSpec, ...]:
    """The tasks that carry every tag of ``tags``, in the registry's order.

    Every task list of the studies and the command line is such a query, so that a task
    added to the registry with its tags joins them and no list goes stale.

    Args:
        *tags: tags the tasks must all carry (none: every task).
        version: only the tasks of this version (``1`` for ``Star6-v1``).
        latest: of the matching tasks of one family (``Star6-v1``, ``Star6-v2``), only
            the newest version's.
        specs: the tasks to search (default: the registry's); for a study's own list
            or a test.

    Returns:
        The matching specs, in the order given.
    """
    pool: Sequence[TaskSpec] = tuple(_SPECS if specs is None else specs)
    want = frozenset(tags)
    out = [t for t in pool if want <= t.tags and (version is None or t.version == version)]
    if latest:
        newest: dict[str, int] = {}
        for t in out:
            newest[t.family] = max(newest.get(t.family, t.version), t.version)
        out = [t for t in out if t.version == newest[t.family]]
    return tuple(out)


def list_tasks(version: int | None = None, *tags: str) -> list[str]:
    """The task names, all or those of one version (0 or 1) and with every tag of ``tags``."""
    return [t.name for t in tasks_with(*tags, version=version)]


def get_task(name: str) -> TaskSpec:
    """The task called ``name``: a short name or a (namespaced) id, in any case.

    Raises:
        ValueError: an unknown name; the message lists the known names and ids.
    """
    if isinstance(name, str):
        text = name.strip()
        if text.startswith(NAMESPACE + "/"):
            text = text[len(NAMESPACE) + 1 :]
        spec = _LOOKUP.get(_key(text))
        if spec is not None:
            return spec
    known = ", ".join(f"{t.name} ({t.gym_id})" if t.gym_id else t.name for t in _SPECS)
    raise ValueError(f"unknown task {name!r}; known tasks: {known}")
