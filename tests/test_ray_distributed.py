"""Ray-distributed evaluation and basin study give the local numbers, bit for bit.

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")

from ray_checks import same_results  # noqa: E402

from formation_env.baselines.distributed import compare_ray  # noqa: E402
from formation_env.baselines.evaluate import compare  # noqa: E402
from formation_env.ray_backend import init_ray, split_evenly  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    init_ray(num_cpus=2)
    yield
    ray.shutdown()


def test_split_evenly_keeps_order_and_balances():
    parts = split_evenly(list(range(7)), 3)
    assert parts == [[0, 1, 2], [3, 4], [5, 6]]
    assert split_evenly([1, 2], 5) == [[1], [2]]
    with pytest.raises(ValueError, match="parts"):
        split_evenly([1], 0)


@pytest.mark.parametrize("backend", ["batch", "env"])
def test_ray_evaluation_equals_local(local_ray, backend):
    seeds = list(range(3, 8))  # 5 seeds over 2 tasks: chunks of 3 and 2
    policies = ["robust", "random"]
    opts = {"max_cycles": 40, "backend": backend}
    local = compare(policies, "ellipse5_v1", seeds, **opts)
    distributed = compare_ray(policies, "ellipse5_v1", seeds, workers=2, **opts)
    same_results(local, distributed)
    assert all(r.extra["ray_tasks"] == 2 for r in distributed.values())
    assert all(r.extra["ray_nodes"] == 1 for r in distributed.values())  # one machine


def test_ray_basin_equals_local(local_ray):
    from formation_env.baselines.basin import basin_study
    from formation_env.baselines.basin_ray import basin_study_ray
    from formation_env.shapes import get_shape

    shape = get_shape("star")
    opts = {"t_max": 1.0, "tol": 0.05, "seed": 3}
    local = basin_study(shape, "robust", 40, np.random.default_rng(3), **opts)
    dist = basin_study_ray(shape, "robust", 40, np.random.default_rng(3), workers=3, **opts)
    for name in ("starts", "success", "reach_time", "fallback"):
        np.testing.assert_array_equal(getattr(local, name), getattr(dist, name))
    assert local.steps == dist.steps
    np.testing.assert_equal(local.summary(), dist.summary())


def test_ray_basin_chunk_that_stops_early_runs_on(local_ray):
    """A chunk whose starts all lie on the curve stops at step 1 alone; the whole batch runs
    on, so the chunk is run again up to the batch's last step (same fallback flags)."""
    from formation_env.baselines.basin import basin_study
    from formation_env.baselines.basin_ray import basin_study_ray
    from formation_env.shapes import get_shape

    shape = get_shape("star")
    far = np.random.default_rng(0).uniform(-4.0, 4.0, size=(8, 2))
    xy = np.concatenate([shape.sample(4), far])
    opts = {"t_max": 1.0, "tol": 0.05}
    local = basin_study(shape, "robust", xy, **opts)
    dist = basin_study_ray(shape, "robust", xy, workers=3, **opts)
    assert not local.success.all()
    assert local.steps == dist.steps == 20
    np.testing.assert_array_equal(local.fallback, dist.fallback)
    np.testing.assert_array_equal(local.reach_time, dist.reach_time)
