"""The random-shape pool, the contour-file cache, the cold-start notice and warm-up, and
the documented tolerance between a sampled-shape batch and single envs."""

from __future__ import annotations

import logging
import pickle
from pathlib import Path

import numpy as np
import pytest

import formation_env
from formation_env import _numba_cache
from formation_env.envs.gym_env import FormationEnv
from formation_env.envs.vector_env import FormationVectorEnv
from formation_env.registration import PRESETS, random_shape_sampler
from formation_env.shapes import ShapePool, load_shape
from formation_env.shapes.pool import default_pool


def test_pool_shapes_depend_on_the_pool_parameters_only() -> None:
    a, b = ShapePool(4, seed=1), ShapePool(4, seed=1)
    a[3]  # built in another order
    np.testing.assert_array_equal(a[1].coeffs, b[1].coeffs)
    np.testing.assert_array_equal(a[3].coeffs, b[3].coeffs)
    assert not np.array_equal(a[1].coeffs, ShapePool(4, seed=2)[1].coeffs)
    assert a[2] is a[2]  # built once, then reused (with its closest-point grid)
    with pytest.raises(IndexError):
        a[4]
    with pytest.raises(ValueError, match="size"):
        ShapePool(0)


def test_pool_sampler_is_seeded_by_the_env_generator() -> None:
    pool = ShapePool(8, seed=3)
    draws = [pool(np.random.default_rng(5)) for _ in range(2)]
    assert draws[0] is draws[1]
    rng = np.random.default_rng(0)
    seq = [pool(rng) for _ in range(20)]
    assert len({id(s) for s in seq}) > 1  # different episodes, different shapes
    assert all(s.n_harmonics == 7 for s in seq)


def test_random_shape_preset_draws_from_the_default_pool() -> None:
    assert PRESETS["formation_env/RandomShape-v0"]["shape_sampler"] is random_shape_sampler
    env = FormationEnv(**PRESETS["formation_env/RandomShape-v0"])
    env.reset(seed=0)
    first = env.shape
    assert any(first is default_pool()[i] for i in default_pool()._shapes)
    env.reset(seed=0)
    assert env.shape is first  # the same seed, the same (prebuilt) shape
    assert pickle.loads(pickle.dumps(default_pool())) is default_pool()


def test_contour_files_are_fitted_once_per_content(tmp_path: Path) -> None:
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    path = tmp_path / "blob.csv"
    np.savetxt(path, np.c_[np.cos(t), 0.7 * np.sin(t)], delimiter=",")
    a = load_shape(str(path))
    assert load_shape(str(path)) is a
    np.savetxt(path, np.c_[np.cos(t), 0.6 * np.sin(t)], delimiter=",")  # edited
    b = load_shape(str(path))
    assert b is not a and b.size != a.size


def test_sampled_shape_batch_equals_single_envs_bit_for_bit() -> None:
    """With a shape sampler every swarm of the batch reads its own shape's tables in the
    fused kernel, as a single env does: the same bits."""
    kw = dict(PRESETS["formation_env/RandomShape-v0"], max_cycles=40)
    venv = FormationVectorEnv(num_envs=3, **kw)
    singles = [FormationEnv(**kw) for _ in range(3)]
    vobs, _ = venv.reset(seed=7)
    sobs = [s.reset(seed=7 + i)[0] for i, s in enumerate(singles)]
    rng = np.random.default_rng(0)
    for _ in range(30):
        np.testing.assert_array_equal(vobs, np.stack(sobs))
        act = rng.uniform(-1, 1, (3, 10)).astype(np.float32)
        vobs, vrew, _, _, _ = venv.step(act)
        outs = [s.step(a) for s, a in zip(singles, act)]
        sobs = [o[0] for o in outs]
        np.testing.assert_array_equal(vrew, [o[1] for o in outs])


def test_cold_start_notice_is_given_once(monkeypatch, caplog) -> None:
    monkeypatch.setattr(_numba_cache, "_announced", False)
    monkeypatch.setattr(_numba_cache, "is_cached", lambda dispatcher: False)
    with caplog.at_level(logging.WARNING, logger="formation_env"):
        _numba_cache.announce_if_cold(object())
        _numba_cache.announce_if_cold(object())
    notes = [r.getMessage() for r in caplog.records if "compiling kernels" in r.getMessage()]
    assert len(notes) == 1 and "first run only" in notes[0]


def test_warmup_compiles_or_loads_the_kernels() -> None:
    assert formation_env.warmup() > 0.0
