"""Registration of the environments with Gymnasium and PettingZoo.

Gymnasium ids (each also has a native vector entry point, so
``gymnasium.make_vec(id, num_envs=B, vectorization_mode="vector_entry_point")`` runs all
B swarms in one batched core):

| id | what |
| --- | --- |
| ``formation_env/Formation-v0`` | centralised view of one swarm; every task argument passes through |
| ``formation_env/SingleRobot-v0`` | one unicycle from (2.5, −2) to the 7-harmonic star (paper, section 5.1) |
| ``formation_env/Ellipse5-v0`` | five unicycles on the ellipse (1 harmonic, IP degree 2) |
| ``formation_env/Star6-v0`` | six unicycles on the 7-harmonic star (IP degree 14) |
| ``formation_env/RandomShape-v0`` | five unicycles, a new random 7-harmonic shape each episode |

PettingZoo 1.27 has a registry (``pettingzoo.register`` / ``pettingzoo.make``, separate
for AEC and parallel envs), so the multi-agent env is registered there too as
``formation_env/formation-v0`` (PettingZoo normalises ``formation_v0`` to that):
``pettingzoo.make("parallel", "formation_env/formation_v0", n_robots=8)``.

:func:`register_envs` is idempotent: calling it again registers nothing twice and
emits no "overriding" warnings.
"""  # noqa: E501 - a markdown table

from __future__ import annotations

from typing import Any

__all__ = ["GYM_IDS", "PETTINGZOO_ID", "PRESETS", "random_shape_sampler", "register_envs"]

_ENTRY = "formation_env.envs.gym_env:FormationEnv"
_VECTOR_ENTRY = "formation_env.envs.vector_env:FormationVectorEnv"

def random_shape_sampler(rng: Any) -> Any:
    """A random 7-harmonic shape per episode, drawn from the env's ``np_random``: one of
    the prebuilt pool :func:`formation_env.shapes.pool.default_pool` (each shape and its
    closest-point grid are built once per process, not at every episode).

    A module-level function (not a lambda) so that envs using it pickle.
    """
    from formation_env.shapes.pool import sample_from_default_pool

    return sample_from_default_pool(rng)


#: preset keyword arguments of each Gymnasium id
PRESETS: dict[str, dict[str, Any]] = {
    "formation_env/Formation-v0": {},
    "formation_env/SingleRobot-v0": {
        "shape": "star",
        "n_robots": 1,
        "dynamics": "unicycle",
        "spawn_positions": ((2.5, -2.0),),
    },
    "formation_env/Ellipse5-v0": {"shape": "ellipse", "n_robots": 5, "dynamics": "unicycle"},
    "formation_env/Star6-v0": {"shape": "star", "n_robots": 6, "dynamics": "unicycle"},
    "formation_env/RandomShape-v0": {
        "n_robots": 5,
        "dynamics": "unicycle",
        "shape_sampler": random_shape_sampler,
    },
}
GYM_IDS: tuple[str, ...] = tuple(PRESETS)
#: the PettingZoo id (AEC and parallel registries)
PETTINGZOO_ID = "formation_env/formation-v0"


def register_envs() -> None:
    """Register every id with Gymnasium and PettingZoo (safe to call any number of times)."""
    import gymnasium

    for env_id, kwargs in PRESETS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point=_ENTRY,
            vector_entry_point=_VECTOR_ENTRY,
            kwargs=dict(kwargs),
        )
    try:
        from pettingzoo.env_registry.registration import aec_registry, parallel_registry, register
    except ImportError:  # pragma: no cover - PettingZoo < 1.27 has no registry
        return
    if PETTINGZOO_ID not in aec_registry:
        register("aec", PETTINGZOO_ID, entry_point="formation_env.formation_v0:env")
    if PETTINGZOO_ID not in parallel_registry:
        register("parallel", PETTINGZOO_ID, entry_point="formation_env.formation_v0:parallel_env")
