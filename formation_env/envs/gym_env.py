"""A centralised single-agent Gymnasium view of one swarm (``formation_env/Formation-v0``).

One controller sees every robot and commands all of them: the observation is the
per-robot observations of :class:`~formation_env.envs.pettingzoo_env.FormationParallelEnv`
concatenated robot by robot, ``(N·25,)``, the action the per-robot actions concatenated,
``(2N,)`` (robot i owns entries ``2i, 2i+1``), and the reward is their mean. It runs the
same batched core (B = 1) as the multi-agent env; see that class for the tables.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from formation_env.core.api import (
    RENDER_FPS,
    RENDER_MODES,
    CoreRenderer,
    ResetNeededError,
    actions_from_flat,
    check_render_mode,
    check_reset_options,
    check_seed,
)
from formation_env.core.layout import obs_bounds
from formation_env.core.sim import FormationCore
from formation_env.rewards import TERM_NAMES
from formation_env.task.task_config import TaskConfig

__all__ = ["FormationEnv", "swarm_infos"]

#: per-robot infos of a safety filter, ``(N,)`` arrays in the single env
_SAFETY_KEYS = ("safety_active", "safety_correction")
_FORMATION_KEYS = ("formed", "formed_seconds", "success", "min_pair_distance", "spacing_error")


def swarm_infos(core: FormationCore) -> dict[str, NDArray]:
    """Swarm-level info arrays ``(B,)`` shared by the Gymnasium and the vector env.

    Keys: ``distance_to_curve`` (mean geometric distance), ``spring_error`` (mean over
    robots), ``fraction_in_formation``, ``in_formation`` (all robots), ``reward_terms``
    (term -> mean over robots), and the formation infos of
    :meth:`~formation_env.core.FormationCore.formation_infos` (``formed``,
    ``formed_seconds``, ``success``, ``min_pair_distance``, ``spacing_error``). With a
    safety filter, also per robot ``(B, N)``: ``safety_active`` (the filter changed the
    robot's command this step) and ``safety_correction`` (by how much, m/s).
    """
    means, all_in = core.swarm_means()
    K = len(TERM_NAMES)
    terms = {k: means[:, j] for j, k in enumerate(TERM_NAMES)}
    for k in core.term_names[K:]:
        terms[k] = core.terms[k].mean(axis=-1)
    out = {
        "distance_to_curve": means[:, K],
        "spring_error": means[:, K + 1],
        "fraction_in_formation": means[:, K + 2],
        "in_formation": all_in,
        "reward_terms": terms,
        **core.formation_infos(),
    }
    if core.config.safety_filter is not None:
        out["safety_active"] = core.safety_active.copy()
        out["safety_correction"] = core.safety_correction.copy()
    return out


class FormationEnv(gym.Env):
    """Centralised formation control of one swarm (single-agent Gymnasium env).

    ## Action space

    `Box(-1, 1, (2N,), float32)`: robot i's normalised action is `action[2i:2i+2]`,
    scaled to (u1, u2) for unicycles or (vx, vy) for points as in the multi-agent env.
    Out-of-range values are clipped; NaN/inf or a wrong shape raise `ValueError`.

    ## Observation space

    `Box((N·25,), float32)`: robot i's 25-vector (table in
    :class:`~formation_env.envs.pettingzoo_env.FormationParallelEnv`) at
    `obs[25i:25i+25]`.

    ## Rewards

    The mean over robots of the per-robot rewards. `info["reward_terms"]` holds the mean
    of every unweighted term; `info` also has `distance_to_curve`, `spring_error`,
    `fraction_in_formation` (floats) and `in_formation` (all robots, bool).

    ## Episode end

    Never terminates; truncates after `max_cycles` steps (default 800; 1200 for a formation
    task). A `step()` after the truncation raises `gymnasium.error.ResetNeeded` until
    `reset()`, as the multi-agent env does (Gymnasium's autoreset wrappers and vector envs
    reset a finished episode before they step it again, so they never meet it).

    ## Arguments

    The keyword arguments of the multi-agent env, all passed through, plus `render_mode`.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self.render_mode = check_render_mode(render_mode)
        self._config = TaskConfig.from_kwargs(**kwargs)
        self.core = FormationCore(self._config, 1)
        n = self._config.n_robots
        low, high = obs_bounds(self._config)
        self.observation_space = spaces.Box(
            np.tile(low, n), np.tile(high, n), (n * low.shape[0],), np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
        self._render = CoreRenderer(self.core, self.render_mode)
        #: the episode has ended (truncated) and needs a reset before the next step
        self._ended = False

    @property
    def config(self) -> TaskConfig:
        """The frozen task configuration."""
        return self._config

    @property
    def shape(self) -> Any:
        """The current episode's target ``Shape``."""
        if self.core.shapes[0] is None:
            raise ResetNeededError("the shape is drawn at reset(); call reset() first")
        return self.core.shapes[0]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode; the same seed gives the same episode."""
        check_reset_options(options)
        super().reset(seed=check_seed(seed))
        self.core.reset([self.np_random])
        self._ended = False
        self._render.on_reset()
        if self.render_mode == "human":
            self._render.render()
        return self.core.obs[0].reshape(-1), self._info()

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One control period for all robots."""
        if not self.core.ready[0]:
            raise ResetNeededError("step() called before reset()")
        if self._ended:
            # stepping on would run the swarm past max_cycles, an episode longer than
            # the task's, with its success counters still running
            raise ResetNeededError(
                "step() called after the episode ended (truncated at max_cycles = "
                f"{self._config.max_cycles}); call reset()"
            )
        arr = actions_from_flat(action, self._config.n_robots)
        res = self.core.step(arr[None])
        self._ended = bool(res.truncated[0])
        reward = float(self.core.mean_reward()[0])
        self._render.on_step()
        if self.render_mode == "human":
            self._render.render()
        return res.obs[0].reshape(-1), reward, False, self._ended, self._info()

    def _info(self) -> dict[str, Any]:
        s = swarm_infos(self.core)
        return {
            "distance_to_curve": float(s["distance_to_curve"][0]),
            "spring_error": float(s["spring_error"][0]),
            "fraction_in_formation": float(s["fraction_in_formation"][0]),
            "in_formation": bool(s["in_formation"][0]),
            "reward_terms": {k: float(v[0]) for k, v in s["reward_terms"].items()},
            **{k: v[0].item() for k, v in s.items() if k in _FORMATION_KEYS},
            **{k: s[k][0].copy() for k in _SAFETY_KEYS if k in s},
        }

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        """``rgb_array``: an ``(H, W, 3)`` uint8 frame; ``human``: draw to the window."""
        return self._render.render()

    def close(self) -> None:
        """Close the render window, if any."""
        self._render.close()
