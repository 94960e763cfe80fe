"""One PPO iteration in an RLlib env runner by a plain id, for the Ray tests (Ray must be
there and initialised)."""

from __future__ import annotations

from typing import Any

__all__ = ["sampled_steps_of_one_iteration"]


def sampled_steps_of_one_iteration(env_id: str) -> Any:
    """Register the ids with RLlib, train one tiny PPO iteration on ``env_id`` in one env
    runner and return the env steps it sampled."""
    from ray.rllib.algorithms.ppo import PPOConfig

    from formation_env.training.rllib_env import register_rllib_envs

    register_rllib_envs()
    config = (
        PPOConfig()
        .environment(env_id, env_config={"max_cycles": 50})
        .env_runners(num_env_runners=1)
        .training(train_batch_size_per_learner=100, minibatch_size=50, num_epochs=1)
    )
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()
    return result["env_runners"]["num_env_steps_sampled_lifetime"]
