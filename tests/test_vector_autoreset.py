"""The native vector env's autoreset modes, step by step against Gymnasium's SyncVectorEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers.vector import FlattenObservation, NormalizeObservation

import formation_env  # noqa: F401 - registers the ids
from formation_env.envs.vector_env import FormationVectorEnv

ENV_ID = "formation_env/Formation-v0"
B = 3
KW = {"n_robots": 3, "shape": "ellipse", "max_cycles": 4}


def _pair(mode: AutoresetMode) -> tuple[FormationVectorEnv, SyncVectorEnv]:
    native = gym.make_vec(
        ENV_ID, num_envs=B, vectorization_mode="vector_entry_point", autoreset_mode=mode, **KW
    )
    sync = gym.make_vec(
        ENV_ID, num_envs=B, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **KW
    )
    assert native.metadata["autoreset_mode"] is mode is sync.metadata["autoreset_mode"]
    return native, sync


def _assert_same(native_out: tuple, sync_out: tuple) -> None:
    """Observations, rewards and flags exactly equal; the infos that both carry equal."""
    *n_arrays, n_info = native_out
    *s_arrays, s_info = sync_out
    for n, s in zip(n_arrays, s_arrays):
        np.testing.assert_array_equal(n, s)
    has = s_info["_spring_error"]  # a partial reset has infos of the reset sub-envs only
    assert n_info["_spring_error"][has].all()
    for key in ("spring_error", "distance_to_curve"):
        # swarm means: one batched reduction against B single ones (last-bit round-off)
        np.testing.assert_allclose(n_info[key][has], s_info[key][has], rtol=1e-12, atol=0)
    n_terms, s_terms = n_info["reward_terms"], s_info["reward_terms"]
    np.testing.assert_allclose(n_terms["distance"][has], s_terms["distance"][has], rtol=1e-12)
    assert ("final_obs" in n_info) == ("final_obs" in s_info)
    if "final_obs" in s_info:
        np.testing.assert_array_equal(n_info["_final_obs"], s_info["_final_obs"])
        for i in np.nonzero(s_info["_final_obs"])[0]:
            np.testing.assert_array_equal(n_info["final_obs"][i], s_info["final_obs"][i])
            assert (
                n_info["final_info"]["spring_error"][i] == s_info["final_info"]["spring_error"][i]
            )


def _desync(native: FormationVectorEnv, sync: SyncVectorEnv) -> None:
    """Restart sub-env 1 one step later than the others, so episodes end at different steps."""
    mask = np.array([False, True, False])
    _assert_same(
        native.reset(options={"reset_mask": mask.copy()}),
        sync.reset(options={"reset_mask": mask.copy()}),
    )


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_autoreset_mode_equals_sync_vector_env(mode):
    native, sync = _pair(mode)
    _assert_same(native.reset(seed=7), sync.reset(seed=7))
    rng = np.random.default_rng(0)
    ended_steps = 0
    for t in range(14):
        if t == 1:
            _desync(native, sync)
        a = rng.uniform(-1, 1, native.action_space.shape)
        n_out, s_out = native.step(a), sync.step(a)
        _assert_same(n_out, s_out)
        ended_steps += int(s_out[3].any())
    assert ended_steps >= 4  # ends of all sub-envs together and of sub-env 1 apart


def test_autoreset_disabled_equals_sync_vector_env_and_refuses_a_step_after_the_end():
    native, sync = _pair(AutoresetMode.DISABLED)
    _assert_same(native.reset(seed=3), sync.reset(seed=3))
    rng = np.random.default_rng(1)
    for _ in range(10):
        a = rng.uniform(-1, 1, native.action_space.shape)
        n_out, s_out = native.step(a), sync.step(a)
        _assert_same(n_out, s_out)
        truncated = s_out[3]
        if truncated.any():
            with pytest.raises(ResetNeeded, match=r"sub-env\(s\) \[0, 1, 2\].*DISABLED"):
                native.step(a)
            _assert_same(
                native.reset(options={"reset_mask": truncated.copy()}),
                sync.reset(options={"reset_mask": truncated.copy()}),
            )
        assert "final_obs" not in n_out[-1]


def test_autoreset_mode_default_and_bad_value():
    venv = FormationVectorEnv(num_envs=2, n_robots=2)
    assert venv.autoreset_mode is venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert FormationVectorEnv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    venv = FormationVectorEnv(num_envs=2, n_robots=2, autoreset_mode="NextStep")
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert FormationVectorEnv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP  # class kept
    with pytest.raises(ValueError, match="autoreset_mode must be.*'later'"):
        FormationVectorEnv(num_envs=2, autoreset_mode="later")


def test_gymnasium_vector_observation_wrappers_work_in_next_step_mode():
    venv = gym.make_vec(
        ENV_ID,
        num_envs=B,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.NEXT_STEP,
        **KW,
    )
    wrapped = NormalizeObservation(FlattenObservation(venv))
    obs, _ = wrapped.reset(seed=0)
    assert obs.shape == (B, venv.single_observation_space.shape[0])
    for _ in range(6):  # across an autoreset
        obs, rew, term, trunc, _ = wrapped.step(wrapped.action_space.sample())
        assert np.isfinite(obs).all() and obs.shape[0] == B
    with pytest.raises(ValueError, match="NEXT_STEP"):  # Gymnasium's own check
        NormalizeObservation(FormationVectorEnv(num_envs=2, n_robots=2))


def test_make_vec_with_per_env_wrappers_uses_the_sync_mode():
    venv = gym.make_vec(
        ENV_ID,
        num_envs=2,
        vectorization_mode="sync",
        wrappers=[gym.wrappers.NormalizeObservation],
        **KW,
    )
    obs, _ = venv.reset(seed=0)
    obs, *_ = venv.step(venv.action_space.sample())
    assert obs.shape == (2, venv.single_observation_space.shape[0])


def test_close_after_a_constructor_error_raises_nothing():
    """gymnasium 1.1/1.2 call close() from __del__ on the half-built instance."""
    venv = FormationVectorEnv.__new__(FormationVectorEnv)
    with pytest.raises(ValueError, match="num_envs"):
        venv.__init__(num_envs=0)
    venv.close()  # AttributeError '_render' before the fix
    assert venv.closed
