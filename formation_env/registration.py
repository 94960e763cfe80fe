"""Registration of the environments with Gymnasium and PettingZoo.

Every id comes from the task registry (:mod:`formation_env.task.registry`, where the
tasks are tabulated). Each Gymnasium id also has a native vector entry point, so
``gymnasium.make_vec(id, num_envs=B, vectorization_mode="vector_entry_point")`` runs all
B swarms in one batched core:

| id | what |
| --- | --- |
| ``formation_env/Formation-v0`` | centralised view of one swarm; every task argument passes through |
| ``formation_env/SingleRobot-v0`` | one unicycle from (2.5, −2) to the 7-harmonic star (paper, section 5.1) |
| ``formation_env/Ellipse5-v0`` | five unicycles on the ellipse (1 harmonic, IP degree 2) |
| ``formation_env/Star6-v0`` | six unicycles on the 7-harmonic star (IP degree 14) |
| ``formation_env/RandomShape-v0`` | five unicycles, a new random 7-harmonic shape each episode |
| ``formation_env/Formation-v1`` | the v1 defaults (even spacing); every task argument passes through |
| ``formation_env/Ellipse5-v1``, ``Star6-v1`` | evenly spread on the ellipse / the star |
| ``formation_env/Ellipse5Chain-v1``, ``Star6Chain-v1`` | one chain with gaps of d_des = 0.1 |
| ``formation_env/RandomShape-v1`` | evenly spread on a new random shape each episode |
| ``formation_env/Star24-v1`` | 24 unicycles evenly spread on the star |
| ``formation_env/Switch-v1`` | six unicycles re-forming ellipse → star → heart, a switch every 20 s |
| ``formation_env/Moving-v1`` | six unicycles on a star gliding along a closed path and turning |
| ``formation_env/Breathing-v1`` | six unicycles on a star whose scale breathes between 0.7 and 1.3 |
| ``formation_env/Formation-v2``, ``Ellipse5-v2``, ``Star6-v2``, ``Ellipse5Chain-v2``, ``Star6Chain-v2``, ``RandomShape-v2``, ``Star24-v2``, ``Switch-v2``, ``Moving-v2``, ``Breathing-v2`` | the v1 task with the reward that learns and the length model's episode length |

Each id is registered as its task (``task=<name>``), so keyword arguments change the
task's fields (a partial ``reward_weights`` only the terms it names).

PettingZoo 1.27 has a registry (``pettingzoo.register`` / ``pettingzoo.make``, separate
for AEC and parallel envs). The multi-agent env is registered there as
``formation_env/formation-v0`` (PettingZoo normalises ``formation_v0`` to that),
``formation_env/formation-v1`` and ``formation-v2`` (the v1 / v2 defaults), and every Gymnasium id above has a
PettingZoo counterpart of the same name with the same task:
``pettingzoo.make("parallel", "formation_env/Star6-v1")``.

:func:`register_envs` is idempotent: calling it again registers nothing twice and
emits no "overriding" warnings.
"""  # noqa: E501 - a markdown table

from __future__ import annotations

from typing import Any

from formation_env.task.registry import NAMESPACE, TASKS, random_shape_sampler

__all__ = [
    "GYM_IDS",
    "PETTINGZOO_ID",
    "PETTINGZOO_IDS",
    "PRESETS",
    "random_shape_sampler",
    "register_envs",
]

_ENTRY = "formation_env.envs.gym_env:FormationEnv"
_VECTOR_ENTRY = "formation_env.envs.vector_env:FormationVectorEnv"

#: preset keyword arguments of each Gymnasium id
PRESETS: dict[str, dict[str, Any]] = {
    t.full_id: dict(t.env_kwargs) for t in TASKS.values() if t.full_id is not None
}
GYM_IDS: tuple[str, ...] = tuple(PRESETS)
#: the PettingZoo id of the v0 module (AEC and parallel registries)
PETTINGZOO_ID = f"{NAMESPACE}/formation-v0"
#: every PettingZoo id -> (module, preset keyword arguments)
PETTINGZOO_IDS: dict[str, tuple[str, dict[str, Any]]] = {
    PETTINGZOO_ID: ("formation_env.formation_v0", {}),
    f"{NAMESPACE}/formation-v1": ("formation_env.formation_v1", {}),
    f"{NAMESPACE}/formation-v2": ("formation_env.formation_v2", {}),
    **{env_id: ("formation_env.formation_v0", kwargs) for env_id, kwargs in PRESETS.items()},
}
#: the keyword arguments each id is registered with: the task itself, by name, so that the
#: caller's keywords override its fields (a partial ``reward_weights`` only the terms it
#: names) rather than replace whole arguments
_REGISTERED: dict[str, dict[str, Any]] = {
    t.full_id: {"task": t.name} for t in TASKS.values() if t.full_id is not None
}


def register_envs() -> None:
    """Register every id with Gymnasium and PettingZoo (safe to call any number of times)."""
    import gymnasium

    for env_id in PRESETS:
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point=_ENTRY,
            vector_entry_point=_VECTOR_ENTRY,
            kwargs=dict(_REGISTERED[env_id]),
        )
    try:
        from pettingzoo.env_registry.registration import aec_registry, parallel_registry, register
    except ImportError:  # PettingZoo < 1.27 has no registry
        return
    for env_id, (module, kwargs) in PETTINGZOO_IDS.items():
        # the preset's episode length goes in the spec's own max_cycles field: PettingZoo's
        # make(id, max_cycles=M) only fills in max_cycles where the kwargs lack it, so a
        # length inside the kwargs silently won over the caller's
        rest = dict(_REGISTERED.get(env_id, kwargs))
        cycles = kwargs.get("max_cycles")
        for kind, entry in (("aec", "env"), ("parallel", "parallel_env")):
            if env_id not in (aec_registry if kind == "aec" else parallel_registry):
                register(
                    kind, env_id, entry_point=f"{module}:{entry}", kwargs=dict(rest),
                    max_cycles=cycles,
                )  # fmt: skip
