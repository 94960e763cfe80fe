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
    from rllib_smoke import sampled_steps_of_one_iteration

    assert sampled_steps_of_one_iteration("formation_env/Star6-v1") >= 100
