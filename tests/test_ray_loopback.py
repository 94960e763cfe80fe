"""The Ray the package starts on its own listens on 127.0.0.1 only.

An embedded Ray (``init_ray()`` without an address, what every Ray command, test and
benchmark of the package starts) serves one process on one machine: its GCS, raylet,
agents, task workers and RLlib env runners must not be reachable from the network. On
Linux Ray replaces a 127.0.0.1 it is given by the machine's outward address (and then
listens on every interface); ``init_ray`` keeps it, and these tests check the outcome:
the advertised addresses and the sockets that are actually open.

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")

from ray_checks import env_runner_node_ids, listening_sockets, off_loopback  # noqa: E402

from formation_env.ray_backend import LOOPBACK, init_ray, is_loopback_address  # noqa: E402


@pytest.fixture(scope="module")
def embedded_ray():
    """A fresh embedded Ray (whatever another test module left running is shut down)."""
    if ray.is_initialized():
        ray.shutdown()
    init_ray(num_cpus=2)
    yield ray
    ray.shutdown()


@ray.remote
def _where() -> tuple[str, str]:
    return ray.util.get_node_ip_address(), ray.get_runtime_context().get_node_id()


def test_loopback_addresses_are_recognised():
    assert LOOPBACK == "127.0.0.1"
    for address in ("127.0.0.1:6379", "localhost:6379", "[::1]:6379", "127.0.0.1"):
        assert is_loopback_address(address), address
    for address in (None, "", "auto", "10.0.0.5:6379", "ray://127.0.0.1:10001", "0.0.0.0:6379"):
        assert not is_loopback_address(address), address


def test_embedded_ray_advertises_loopback_only(embedded_ray):
    nodes = [n for n in ray.nodes() if n["Alive"]]
    assert [n["NodeManagerAddress"] for n in nodes] == [LOOPBACK]
    assert ray.get_runtime_context().gcs_address.startswith(f"{LOOPBACK}:")
    assert ray._private.worker.global_worker.node.node_ip_address == LOOPBACK
    ip, _ = ray.get(_where.remote())
    assert ip == LOOPBACK


def test_embedded_ray_listens_on_loopback_only(embedded_ray):
    ray.get(_where.remote())  # at least one task worker is up
    sockets = listening_sockets()
    names = {name for name, *_ in sockets}
    assert {"gcs_server", "raylet"} <= names, sockets  # the check sees Ray's processes
    assert off_loopback(sockets) == []


def test_ray_switch_is_restored_after_start(embedded_ray):
    """Ray's single-machine switch is flipped only while ``ray.init`` runs."""
    import ray._private.ray_constants as constants

    assert constants.ENABLE_RAY_CLUSTER is True


def test_rllib_env_runner_runs_and_listens_on_loopback(embedded_ray):
    from formation_env.training.rllib_env import register_rllib_envs
    from formation_env.training.rllib_ppo import Args, build_config

    args = Args(
        task="Ellipse5-v2",
        num_env_runners=1,
        num_envs_per_runner=2,
        train_batch_size=500,
        minibatch_size=100,
        num_epochs=1,
        train_max_cycles=50,
        eval_every=0,
        checkpoint_every=0,
        tensorboard=False,
        progress_bar=False,
    )
    register_rllib_envs()
    algo = build_config(args).build_algo()
    try:
        result = algo.train()
        (runner_node,) = env_runner_node_ids(algo)
        sockets = listening_sockets()
    finally:
        algo.stop()
    assert result["env_runners"]["num_env_steps_sampled_lifetime"] > 0
    (node,) = [n for n in ray.nodes() if n["Alive"]]
    assert runner_node == node["NodeID"] and node["NodeManagerAddress"] == LOOPBACK
    assert any(name.startswith("ray::") for name, *_ in sockets), sockets
    assert off_loopback(sockets) == []
