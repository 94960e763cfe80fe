"""``register_rllib_envs`` alone makes the plain ids work in RLlib env runners, also on a Ray
that the user started without the package's worker setup hook.

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def users_own_ray():
    ray.init(num_cpus=2, include_dashboard=False)  # no worker_process_setup_hook
    yield
    ray.shutdown()


def test_plain_id_in_env_runners_through_rllib_registry(users_own_ray):
    from ray.rllib.algorithms.ppo import PPOConfig

    from formation_env.training.rllib_env import register_rllib_envs

    register_rllib_envs()
    config = (
        PPOConfig()
        .environment("formation_env/Star6-v1", env_config={"max_cycles": 50})
        .env_runners(num_env_runners=1)
        .training(train_batch_size_per_learner=100, minibatch_size=50, num_epochs=1)
    )
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()
    assert result["env_runners"]["num_env_steps_sampled_lifetime"] >= 100
