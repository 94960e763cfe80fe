"""A real multi-node Ray cluster on one machine: a head and two worker nodes, all on 127.0.0.1.

``ray.cluster_utils.Cluster`` starts each node as its own raylet (the processes a
``ray start`` on another machine would start), so the driver joins it as it joins any
cluster (``init_ray(address=...)``), and Ray schedules across nodes as it would across
machines. On it:

- the RLlib recipe's env runners go where the custom resource is (``env_runner_resource``):
  on the two worker nodes, not on the head, where the driver and its learner run;
- ``evaluate --backend ray`` (``compare_ray``) and ``basin --backend ray`` give the local
  results bit for bit, their tasks spread over more than one node;
- every node advertises 127.0.0.1 and every socket of the cluster listens on it.

The cluster keeps its files in a temporary folder of its own (``RAY_TMPDIR``), so that its
``ray_current_cluster`` file cannot redirect another Ray on the same machine, and runs with
Ray's token authentication, Ray's default (the driver joins with the token, as on a real
cluster).

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import shutil
import tempfile

import numpy as np
import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")

from ray_checks import (  # noqa: E402
    env_runner_node_ids,
    listening_sockets,
    off_loopback,
    same_results,
)

from formation_env.ray_backend import LOOPBACK, init_ray  # noqa: E402

#: the custom resource that marks the nodes the env runners may use
SAMPLER = "sampler"


@pytest.fixture(scope="module")
def cluster():
    """Head (1 CPU) and two worker nodes (1 CPU and 2 ``sampler`` each), the driver joined."""
    from ray.cluster_utils import Cluster

    if ray.is_initialized():  # another module's Ray: this one needs a fresh driver
        ray.shutdown()
    tmp = tempfile.mkdtemp(prefix="rayc")  # short: Ray's socket paths must fit 107 bytes
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAY_TMPDIR", tmp)
        head = {"num_cpus": 1, "node_ip_address": LOOPBACK, "include_dashboard": False}
        c = Cluster(initialize_head=True, head_node_args=head)
        try:
            for _ in range(2):
                c.add_node(num_cpus=1, resources={SAMPLER: 2}, node_ip_address=LOOPBACK)
            c.wait_for_nodes()
            init_ray(address=c.address)
            yield c
        finally:
            ray.shutdown()
            c.shutdown()
            shutil.rmtree(tmp, ignore_errors=True)


def _worker_ids(c) -> set[str]:
    return {n.node_id for n in c.worker_nodes}


def test_cluster_has_three_nodes_on_loopback(cluster):
    nodes = [n for n in ray.nodes() if n["Alive"]]
    assert len(nodes) == 3
    assert {n["NodeManagerAddress"] for n in nodes} == {LOOPBACK}
    assert sum(n["Resources"].get(SAMPLER, 0) for n in nodes) == 4
    assert cluster.address.startswith(f"{LOOPBACK}:")
    assert ray.get_runtime_context().gcs_address == cluster.address
    assert ray.get_runtime_context().get_node_id() == cluster.head_node.node_id  # the driver


def test_rllib_env_runners_run_on_the_worker_nodes(cluster):
    from formation_env.training.rllib_env import register_rllib_envs
    from formation_env.training.rllib_ppo import Args, build_config

    args = Args(
        task="Ellipse5-v2",
        address=cluster.address,
        num_env_runners=2,
        num_envs_per_runner=2,
        env_runner_resource=SAMPLER,
        train_batch_size=1200,
        minibatch_size=200,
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
        for _ in range(2):
            result = algo.train()
        iterations = algo.iteration
        runners = env_runner_node_ids(algo)
        sockets = listening_sockets()
    finally:
        algo.stop()
    assert iterations == 2 and result["env_runners"]["num_env_steps_sampled_lifetime"] > 0
    assert len(runners) == 2
    assert cluster.head_node.node_id not in runners
    # one CPU per worker node: the two runners cannot share one
    assert set(runners) == _worker_ids(cluster)
    assert off_loopback(sockets) == []


def test_ray_evaluation_on_the_cluster_equals_local(cluster):
    from formation_env.baselines.distributed import compare_ray
    from formation_env.baselines.evaluate import compare

    seeds = list(range(10, 16))
    policies = ["robust", "random"]
    opts = {"max_cycles": 40, "backend": "batch"}
    local = compare(policies, "Ellipse5-v2", seeds, **opts)
    distributed = compare_ray(policies, "Ellipse5-v2", seeds, **opts)
    same_results(local, distributed)
    for res in distributed.values():
        assert res.extra["ray_tasks"] == 3  # the cluster's CPUs
        assert res.extra["ray_nodes"] > 1


def test_ray_basin_on_the_cluster_equals_local(cluster):
    from formation_env.baselines.basin import basin_study
    from formation_env.baselines.basin_ray import basin_study_ray
    from formation_env.shapes import get_shape

    shape = get_shape("star")
    opts = {"t_max": 1.0, "tol": 0.05, "seed": 5}
    local = basin_study(shape, "robust", 30, np.random.default_rng(5), **opts)
    dist = basin_study_ray(shape, "robust", 30, np.random.default_rng(5), **opts)
    for name in ("starts", "success", "reach_time", "fallback"):
        np.testing.assert_array_equal(getattr(local, name), getattr(dist, name))
    assert local.steps == dist.steps


def test_every_cluster_socket_listens_on_loopback(cluster):
    sockets = listening_sockets()
    assert sum(name == "raylet" for name, *_ in sockets) >= 6  # 2 ports on each of 3 nodes
    assert off_loopback(sockets) == []
