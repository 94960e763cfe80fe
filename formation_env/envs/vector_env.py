"""The native Gymnasium VectorEnv: B swarms stepped together by the batched core.

``gymnasium.make_vec("formation_env/Formation-v0", num_envs=B,
vectorization_mode="vector_entry_point")`` returns :class:`FormationVectorEnv`. Each
sub-environment is one swarm seen centrally, exactly like ``Formation-v0``: observation
``(N·25,)``, action ``(2N,)``, reward = mean over robots. There is no Python loop over
sub-environments in ``step`` (only in ``reset``, to draw from each sub-env's own
Generator, which makes sub-env i equal to a single env seeded with ``seed + i``).

Autoreset mode (``autoreset_mode=``, as Gymnasium's own vector envs take it; it is
``metadata["autoreset_mode"]``), with the semantics of ``SyncVectorEnv``:

``AutoresetMode.SAME_STEP`` (the default)
    When a sub-env truncates, the same ``step`` call resets it and returns the *new*
    episode's first observation; the last observation of the finished episode is in
    ``infos["final_obs"][i]`` (object array, ``infos["_final_obs"]`` is the mask) and its
    info in ``infos["final_info"]``. The default because no step is wasted on a reset
    (every swarm truncates at the same step, so NEXT_STEP spends one whole batched step
    per episode on resets) and because it is what stable-baselines3's VecEnv expects
    (``terminal_observation``; the project's SB3 adapters use the batched core directly).
``AutoresetMode.NEXT_STEP``
    A truncating step returns the last observation of the episode; the *next* ``step``
    resets the sub-envs that ended (their actions are ignored) and returns the first
    observation of the new episode with reward 0 and ``truncated`` False. Gymnasium's
    vector observation wrappers (``NormalizeObservation``, ``FlattenObservation`` …)
    need this mode.
``AutoresetMode.DISABLED``
    Nothing resets by itself: after a truncation, ``step`` refuses (``ResetNeeded``)
    until ``reset(options={"reset_mask": truncated})`` (or a full ``reset()``) has
    restarted the sub-envs that ended.

``gymnasium.make_vec`` passes ``autoreset_mode=`` through to this class. Gymnasium itself
refuses ``make_vec(..., wrappers=[...])`` with ``vectorization_mode="vector_entry_point"``
(its wrappers wrap one env, and here no single env exists): apply Gymnasium's *vector*
wrappers (``gymnasium.wrappers.vector``) to this env instead, or use
``vectorization_mode="sync"`` for per-env wrappers.

``reset(options={"reset_mask": mask})`` resets only the masked sub-envs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from formation_env.core.api import (
    RENDER_FPS,
    CoreRenderer,
    ResetNeededError,
    actions_from_batch,
    check_render_mode,
    check_reset_options,
    check_seed,
)
from formation_env.core.layout import obs_bounds
from formation_env.core.sim import FormationCore
from formation_env.envs.gym_env import swarm_infos
from formation_env.task.task_config import TaskConfig

__all__ = ["FormationVectorEnv"]


def _with_masks(
    infos: dict[str, Any], num_envs: int, mask: NDArray[np.bool_] | None = None
) -> dict[str, Any]:
    """Add Gymnasium's ``_key`` masks (all True) to a dict of batched infos.

    Every key of one call shares one mask array (every sub-env reports every key); a
    fresh one per call, so a mask kept from an earlier step never changes.
    """
    if mask is None:
        mask = np.ones(num_envs, dtype=bool)
    out: dict[str, Any] = {}
    for k, v in infos.items():
        out[k] = _with_masks(v, num_envs, mask) if isinstance(v, dict) else v
        out[f"_{k}"] = mask
    return out


class FormationVectorEnv(VectorEnv):
    """B independent swarms, each a centralised ``Formation-v0`` sub-env (see module doc).

    Args:
        num_envs: B ≥ 1.
        render_mode: ``None`` or ``"rgb_array"`` (renders sub-env 0; ``render()``
            returns a one-frame tuple).
        max_episode_steps: accepted for ``gymnasium.make_vec``; overrides ``max_cycles``.
        autoreset_mode: an ``AutoresetMode`` or its value (``"SameStep"``, ``"NextStep"``,
            ``"Disabled"``); see the module doc.
        **kwargs: the task arguments of the multi-agent env.
    """

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array"],
        "render_fps": RENDER_FPS,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.SAME_STEP,
        **kwargs: Any,
    ) -> None:
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or num_envs < 1
        ):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.render_mode = check_render_mode(render_mode, ("rgb_array",))
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        if max_episode_steps is not None:
            kwargs["max_cycles"] = max_episode_steps
        self._config = TaskConfig.from_kwargs(**kwargs)
        self.num_envs = int(num_envs)
        self.core = FormationCore(self._config, self.num_envs)
        n = self._config.n_robots
        low, high = obs_bounds(self._config)
        self.single_observation_space = spaces.Box(
            np.tile(low, n), np.tile(high, n), (n * low.shape[0],), np.float32
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] | None = None
        #: sub-envs whose episode ended at the last step (NEXT_STEP resets them next step)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._render = CoreRenderer(self.core, self.render_mode)

    @property
    def config(self) -> TaskConfig:
        """The frozen task configuration (shared by all sub-envs)."""
        return self._config

    @property
    def shapes(self) -> list[Any]:
        """The current target shape of every sub-env (one shared object without a sampler)."""
        return list(self.core.shapes)

    def _seed(self, seed: Any, mask: NDArray[np.bool_] | None = None) -> None:
        """Seed the sub-envs: all of them, or only those in ``mask``.

        Why the mask: a masked reset must not reseed the sub-envs it leaves running, or
        their next episode would replay their first.
        """
        if seed is None:
            if self._rngs is None:
                self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
            return
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            base = check_seed(seed)
            assert base is not None
            seeds: list[int | None] = [base + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple, np.ndarray)):
            seeds = [check_seed(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"need {self.num_envs} seeds (one per sub-env), got {len(seeds)}")
        else:
            raise ValueError(
                f"seed must be None, a non-negative integer or a list of {self.num_envs} "
                f"seeds, got {seed!r}"
            )
        if mask is None or self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            return
        for i in np.nonzero(mask)[0].tolist():
            self._rngs[i] = seeding.np_random(seeds[i])[0]

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset all sub-envs (or those in ``options["reset_mask"]``).

        ``seed``: an int gives sub-env i the seed ``seed + i``; a list gives one seed each.
        With a ``reset_mask``, only the masked sub-envs take their seed.
        """
        opts = check_reset_options(options, ("reset_mask",))
        index = None
        mask = None
        if "reset_mask" in opts:
            mask = np.asarray(opts["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},)")
            if not self.core.ready.all() and not mask.all():
                raise ResetNeededError("the first reset must reset every sub-env")
            index = np.nonzero(mask)[0]
        self._seed(seed, mask)
        assert self._rngs is not None
        self.core.reset(self._rngs, index)
        self._ended[slice(None) if index is None else index] = False
        if index is None or 0 in index:
            self._render.on_reset()
        return self.core.obs.reshape(self.num_envs, -1), self._infos()

    def step(
        self, actions: Any
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every sub-env; ended ones are reset as ``autoreset_mode`` says (module doc)."""
        if not self.core.ready.all():
            raise ResetNeededError("step() called before reset()")
        arr = actions_from_batch(actions, self.num_envs, self._config.n_robots)
        ended = self._ended
        if ended.any():
            if self.autoreset_mode is AutoresetMode.DISABLED:
                mask = ended.tolist()
                raise ResetNeededError(
                    f"sub-env(s) {np.nonzero(ended)[0].tolist()} ended and autoreset_mode is "
                    f"DISABLED; call reset(options={{'reset_mask': np.array({mask})}}) first"
                )
            if self.autoreset_mode is AutoresetMode.NEXT_STEP:
                return self._step_next(arr, ended.copy())
        res = self.core.step(arr)
        B = self.num_envs
        obs = res.obs.reshape(B, -1)
        infos = self._infos()
        reward = self.core.mean_reward()
        terminated = np.zeros(B, dtype=bool)
        truncated = res.truncated.copy()
        if self.autoreset_mode is not AutoresetMode.SAME_STEP:
            self._ended = truncated.copy()
            self._render.on_step()
            return obs, reward, terminated, truncated, infos
        if truncated.any():
            done = np.nonzero(truncated)[0]
            final_obs = np.full(B, None, dtype=object)
            for i in done.tolist():
                final_obs[i] = obs[i]
            final_info = infos
            assert self._rngs is not None
            self.core.reset(self._rngs, done)
            obs = self.core.obs.reshape(B, -1)
            infos = self._infos()
            infos["final_obs"] = final_obs
            infos["_final_obs"] = truncated.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = truncated.copy()
            if truncated[0]:
                self._render.on_reset()
        else:
            self._render.on_step()
        return obs, reward, terminated, truncated, infos

    def _step_next(
        self, arr: NDArray[np.float64], ended: NDArray[np.bool_]
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        """NEXT_STEP: reset the sub-envs that ended, step the others."""
        B = self.num_envs
        assert self._rngs is not None
        if ended.all():  # the usual case (one max_cycles for all): no step is computed
            truncated = np.zeros(B, dtype=bool)
            reward = np.zeros(B)
        else:
            # the batched core steps every swarm; the ended ones are then reset over it
            # (stepping draws no randomness, so the others see exactly a per-env step)
            res = self.core.step(arr)
            truncated = res.truncated & ~ended
            reward = np.where(ended, 0.0, self.core.mean_reward())
        self.core.reset(self._rngs, np.nonzero(ended)[0])
        self._ended = truncated.copy()
        if ended[0]:
            self._render.on_reset()
        else:
            self._render.on_step()
        obs = self.core.obs.reshape(B, -1)
        return obs, reward, np.zeros(B, dtype=bool), truncated, self._infos()

    def _infos(self) -> dict[str, Any]:
        return _with_masks(swarm_infos(self.core), self.num_envs)

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """``rgb_array``: a one-frame tuple showing sub-env 0."""
        frame = self._render.render()
        return None if frame is None else (frame,)

    def close_extras(self, **kwargs: Any) -> None:
        """Release the renderer (if the constructor got as far as making one)."""
        # gymnasium 1.1/1.2 call close() from __del__, also after a constructor error
        render = getattr(self, "_render", None)
        if render is not None:
            render.close()


def _autoreset_mode(value: str | AutoresetMode) -> AutoresetMode:
    """``value`` as an ``AutoresetMode`` (the enum or its string value), else ValueError."""
    if isinstance(value, AutoresetMode):
        return value
    try:
        return AutoresetMode(value)
    except ValueError:
        valid = [m.value for m in AutoresetMode]
        raise ValueError(
            f"autoreset_mode must be an AutoresetMode or one of {valid}, got {value!r}"
        ) from None
