"""The multi-agent formation environment (PettingZoo ParallelEnv) and its AEC version.

The env is a thin packing layer over :class:`formation_env.core.FormationCore` with one
swarm (B = 1): agent keys are precomputed and the only per-agent Python work is building
the returned dicts.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import NDArray
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from formation_env.core.api import (
    RENDER_FPS,
    RENDER_MODES,
    CoreRenderer,
    ResetNeededError,
    actions_from_dict,
    check_render_mode,
    check_reset_options,
    check_seed,
)
from formation_env.core.layout import obs_bounds
from formation_env.core.sim import FormationCore
from formation_env.rewards import info_key
from formation_env.task.task_config import TaskConfig

__all__ = ["FormationParallelEnv", "parallel_env", "env", "raw_env"]


class FormationParallelEnv(ParallelEnv):
    """Shape formation by a swarm of robots (Esin & Ünel): every robot is an agent.

    N robots (unicycles, eq. (6), or point particles, eq. (16)) must reach a closed
    target curve and spread along it keeping a spring distance ``d_des`` to their two
    nearest neighbours. The curve is given twice, as in the paper: as an implicit
    polynomial F (its normalised value and gradient are sensed, phase 1) and as an
    elliptic Fourier descriptor (the closest curve point and the phase-2 tracking target).

    ## Agents

    | | |
    | --- | --- |
    | agents | `robot_0 … robot_{N−1}` (`possible_agents`, fixed) |
    | parallel | all agents act every step |
    | public task spec | `env.shape` (this episode's `Shape`), `env.config` (`TaskConfig`) |
    | global state | `state()` / `state_space`: all observations + elapsed fraction |

    ## Action space

    `Box(-1, 1, (2,), float32)` per agent. Values outside [−1, 1] are clipped; NaN or inf,
    a wrong shape, or a missing or unknown agent key raise `ValueError`.

    | index | unicycle (`dynamics="unicycle"`) | point (`dynamics="point"`) |
    | --- | --- | --- |
    | 0 | forward speed u1 = a0 · v_max | vx = a0 · v_max |
    | 1 | turn rate u2 = a1 · w_max | vy = a1 · v_max (then ‖v‖ ≤ v_max) |

    Controls are held over the control period `dt` and integrated exactly.

    ## Observation space

    `Box(low, high, (25,), float32)` per agent on a v0 task, `(29,)` on a task with a
    `spacing` (v1: the four ring fields last), local to the robot as the paper's robots
    sense, plus its pose in the shape frame (the nonholonomic block of section 4.4 uses
    pose feedback). Values are clipped to the bounds; each step returns new arrays.
    Frames: the *shape frame* is the world frame translated to `shape.center`; the *robot
    frame* is rotated by the heading θ, `v_robot = R(−θ) v_world`, so
    `v_world = (c·x − s·y, s·x + c·y)` with c, s = obs[0], obs[1] (points keep θ = 0).
    A: `arena_half_size`, R: `sensing_radius`, s: `shape.size`.

    | index | name | meaning | min | max |
    | --- | --- | --- | --- | --- |
    | 0 | `cos_heading` | cos θ, own heading (world = shape frame) | −1 | 1 |
    | 1 | `sin_heading` | sin θ | −1 | 1 |
    | 2–3 | `control` | last applied control, normalised: (u1/v_max, u2/w_max) for unicycles, (vx/v_max, vy/v_max) for points (own speed) | −1 | 1 |
    | 4–5 | `position` | own position in the shape frame: (x − cx, y − cy) | −2A | 2A |
    | 6 | `F` | tanh(F/s): normalised algebraic distance (s = shape.size; < 0 inside) | −1 | 1 |
    | 7–8 | `grad_dir` | ∇F/‖∇F‖ in the robot frame (0 where ∇F = 0) | −1 | 1 |
    | 9–10 | `to_curve` | closest EFD curve point minus own position, robot frame | −3A | 3A |
    | 11–12 | `tangent` | unit tangent of the curve (counter-clockwise) there, robot frame | −1 | 1 |
    | 13 | `signed_distance` | geometric distance to the curve, sign of F (< 0 inside) | −3A | 3A |
    | 14–15 | `nb0_rel` | nearest neighbour minus own position, robot frame (0 if unsensed) | −R | R |
    | 16 | `nb0_error` | d₀ − d_des for the nearest neighbour (0 if unsensed) | −d_des | R − d_des |
    | 17–18 | `nb1_rel` | second-nearest neighbour minus own position, robot frame | −R | R |
    | 19 | `nb1_error` | d₁ − d_des for the second-nearest neighbour (0 if unsensed) | −d_des | R − d_des |
    | 20–21 | `nb_mask` | 1 where neighbour slot 0 / 1 is sensed (within R), else 0 | 0 | 1 |
    | 22–23 | `to_target` | phase-2 EFD tracking target minus own position, robot frame (= to_curve until latched) | −3A | 3A |
    | 24 | `latched` | 1 once the robot has latched its phase-2 target (came on the curve) | 0 | 1 |
    | 25 | `ring_ahead_error` | arc gap to the next robot counter-clockwise along the curve (ring link) minus the desired gap (P/N even, d_des fixed) | −3A | 3A |
    | 26 | `ring_behind_error` | arc gap from the previous robot to this one minus the desired gap | −3A | 3A |
    | 27 | `ring_head` | 1 if this robot's gap ahead is the swarm's largest (the chain's head, fixed spacing) | 0 | 1 |
    | 28 | `ring_tail` | 1 if this robot's gap behind is the swarm's largest (the chain's tail, fixed spacing) | 0 | 1 |

    Index constants: `formation_env.core.OBS_INDEX` (name -> slice).

    ## Rewards

    Per robot, `reward = Σ w_k · term_k` with the weights of `reward_weights`
    (`RewardWeights`); every term is bounded (penalties ≤ 0, bonuses in (0, 1]) and
    reported unweighted in the agent's info as `reward_<term>` (see Infos). A weight of 0
    switches a term off. Weights by task version: v0 (no spacing), v1 and v2 (with a
    `spacing`; v2, the reward PPO learns from, is what a keyword-built formation gets).

    | term | value | v0 | v1 | v2 |
    | --- | --- | --- | --- | --- |
    | `distance` | −s·log(1 + \\|F\\|/s) (≈ −\\|F\\|, the algebraic distance of eq. (19), near the curve; logarithmic far away) | 1 | 1 | 0 |
    | `spring` | −mean over existing neighbour slots of min(\\|d − d_des\\|, R − d_des) (eq. (18)) | 1 | 0 | 0 |
    | `collision` | −(number of the two nearest neighbours closer than 2·robot_radius) | 0 | 0 | 3 |
    | `effort` | −mean(a²) of the normalised action | 0 | 0 | 0 |
    | `tracking` | −‖p − p*‖ to the env's tracking target once latched, else to the closest curve point | 0 | 0 | 0 |
    | `geometric` | −δ, the geometric distance to the curve | 0 | 0 | 1 |
    | `precision` | exp(−δ/0.01), a bonus for the last millimetres | 0 | 0 | 1 |
    | `proximity` | −Σ max(0, 1 − d/0.06) over the two sensed nearest neighbours | 0 | 0 | 3 |
    | `spacing` | −\\|g − g*\\|: the link error along the curve (gap to the robot ahead minus P/N or d_des; 0 for the chain's head), tasks with a `spacing` only | — | 1 | 1 |
    | `spacing_precision` | exp(−\\|g − g*\\|/(τ/2)), τ the success criterion's link tolerance, tasks with a `spacing` only | — | 0 | 1 |

    The env's *tracking target* p* is a reference point of the observation and the
    `tracking` term, not the controller's phase-2 target: it latches the closest curve
    point within `curve_tolerance` and advances at `tracking_rate` in the EFD parameter.
    The analytic controller keeps its own target (`ControllerParams.switch_distance`,
    `omega`, eq. (26)).

    Robots are not physical obstacles to each other. With `safety_filter="barrier"`
    every action passes through a decentralised barrier-certificate filter first
    (`formation_env.safety`): no pair comes closer than `safety_distance`, and robots
    stay inside the arena.

    ## Infos

    `infos[agent]` is a flat dict of numbers (no nested dicts, so TorchRL's
    `PettingZooWrapper` and BenchMARL turn it into tensors as it is), after `reset()` and
    every `step()`:

    | key | type | meaning |
    | --- | --- | --- |
    | `reward_<term>` for every term above (`reward_spacing` and `reward_spacing_precision` on a task with a spacing) | float | the unweighted reward terms, one key per term of the task (`formation_env.rewards.term_names(config)`; `terms_from_info(info)` gives the dict term -> value) |
    | `distance_to_curve` | float | geometric distance to the curve |
    | `spring_error` | float | mean \\|d − d_des\\| over sensed neighbours, 0 if none |
    | `in_formation` | bool | with a `spacing`: the robot's share of the success test (on the curve within the criterion's tolerance, its link within the gap tolerance); v0: on the curve within `curve_tolerance` and every existing neighbour sensed within `spring_tolerance` of d_des |
    | `gap_error` | float | tasks with a spacing: the link error along the curve |
    | `safety_active` | bool | with `safety_filter="barrier"`: the filter changed this robot's command this step |
    | `safety_correction` | float | with the filter: by how much, ‖u − u_nom‖ in m/s of the projection point (`formation_env.safety`) |
    | `formed` | bool | the swarm passes the success criterion's test now (`formation_env.task.success`) |
    | `formed_seconds` | float | for how long it has |
    | `success` | bool | whether the episode would succeed if it ended now |
    | `min_pair_distance` | float | the swarm's closest approach of two robots since the reset (as sensed) |

    ## Starting state

    Robots start uniformly at random in the spawn box (the paper's "predefined area",
    default [−2.5, 2.5]²), at least `2·robot_radius` apart, with uniform random headings,
    at rest, unless `spawn_positions` / `spawn_heading` fix them. With a `shape_sampler`
    a new shape is drawn first. All draws come from `env.np_random`, seeded by
    `reset(seed=...)`; the same seed gives the same episode.

    ## Episode end

    Episodes never terminate (formation is a maintenance task: the swarm must keep the
    shape, so reaching it is not an end). They truncate after `max_cycles` steps
    (default 800 = 40 s, 1200 = 60 s for a formation task); then `agents` becomes empty. Stepping before `reset()` or after
    the end raises `gymnasium.error.ResetNeeded`. Robots are confined to the arena
    [−A, A]² (positions are clamped at the wall).

    ## Arguments

    | argument | default | meaning |
    | --- | --- | --- |
    | `shape` | `"star"` | library name, path or `Shape` (7 harmonics, IP degree 14) |
    | `shape_sampler` | `None` | `rng -> Shape`, a new shape every episode |
    | `n_robots` | 6 | N |
    | `dynamics` | `"unicycle"` | `"unicycle"` or `"point"` |
    | `spacing` | `None` | `"even"` (gaps P/N), `"fixed"` (a chain, gaps d_des) or `None` (v0: reach the curve) |
    | `max_cycles` | 800; 1200 with a `spacing` | steps per episode |
    | `dt` (alias `control_period`) | 0.05 | control period in s |
    | `d_des` | 0.1 | desired neighbour distance (paper) |
    | `sensing_radius` | 0.5 | neighbours beyond it are not sensed |
    | `robot_radius` | 0.025 | body radius (2·radius ≤ d_des) |
    | `v_max`, `w_max` | 1.0, 3.0 | actuator limits |
    | `limits` | `RobotLimits()` | the three above as a group |
    | `spawn` | `SpawnRegion()` | spawn box or `(low, high)`; also `spawn_low`, `spawn_high`, `spawn_positions`, `spawn_heading` |
    | `reward_weights` (alias `rewards`) | the task's (table above; v2's with a `spacing`) | dataclass, or a dict that changes only the terms it names |
    | `arena_half_size` | 4.0 | A |
    | `curve_tolerance`, `spring_tolerance` | 0.05, 0.05 | in-formation thresholds |
    | `tracking_rate` | 0.2 | ω of the phase-2 target, rad/s |
    | `config` | `None` | a whole `TaskConfig` to start from |
    | `task` | `None` | a registered task (name or id, e.g. `"Star6-v2"`) to start from; the other arguments change its fields |
    | `render_mode` | `None` | `"human"` (pygame window) or `"rgb_array"` |

    Unknown arguments raise `formation_env.config.UnknownArgumentError` (a `TypeError` and a
    `ValueError`) listing the valid ones.
    """  # noqa: E501 - markdown tables

    metadata: dict[str, Any] = {
        "name": "formation_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self.render_mode = check_render_mode(render_mode)
        self._config = TaskConfig.from_kwargs(**kwargs)
        self.core = FormationCore(self._config, 1)
        n = self._config.n_robots
        self.possible_agents: list[str] = list(self._config.agent_ids)
        self._keys = tuple(self.possible_agents)
        self._key_set = frozenset(self._keys)
        self.agents: list[str] = []
        low, high = obs_bounds(self._config)
        self._obs_spaces = {
            a: spaces.Box(low, high, low.shape, np.float32) for a in self.possible_agents
        }
        self._act_spaces = {
            a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents
        }
        self.state_space = spaces.Box(
            np.concatenate([np.tile(low, n), [0.0]]).astype(np.float32),
            np.concatenate([np.tile(high, n), [1.0]]).astype(np.float32),
            (n * low.shape[0] + 1,),
            np.float32,
        )
        self._info_names: tuple[str, ...] | None = None
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._render = CoreRenderer(self.core, self.render_mode)

    # ------------------------------------------------------------------ public spec
    @property
    def config(self) -> TaskConfig:
        """The frozen task configuration (public task spec)."""
        return self._config

    @property
    def shape(self) -> Any:
        """The current episode's target ``Shape``."""
        if self.core.shapes[0] is None:
            raise ResetNeededError("the shape is drawn at reset(); call reset() first")
        return self.core.shapes[0]

    @property
    def max_cycles(self) -> int:
        """Episode length in steps (settable; the config is replaced, not mutated)."""
        return self._config.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self._config = self._config.replace(max_cycles=value)
        self.core.config = self._config

    @property
    def np_random(self) -> np.random.Generator:
        """The env's Generator (seeded by ``reset(seed=...)``, else from OS entropy)."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._np_random = value

    @property
    def observation_spaces(self) -> dict[str, spaces.Box]:  # type: ignore[override]
        """Per-agent observation spaces."""
        return self._obs_spaces

    @property
    def action_spaces(self) -> dict[str, spaces.Box]:  # type: ignore[override]
        """Per-agent action spaces."""
        return self._act_spaces

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of ``agent`` (the same object every call)."""
        try:
            return self._obs_spaces[agent]
        except KeyError:
            raise ValueError(
                f"unknown agent {agent!r}; agents are {self.possible_agents}"
            ) from None

    def action_space(self, agent: str) -> spaces.Box:
        """The action space of ``agent`` (the same object every call)."""
        try:
            return self._act_spaces[agent]
        except KeyError:
            raise ValueError(
                f"unknown agent {agent!r}; agents are {self.possible_agents}"
            ) from None

    # ------------------------------------------------------------------ API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` reseeds ``np_random`` (same seed, same episode)."""
        seed = check_seed(seed)
        check_reset_options(options, strict=False)
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self.core.reset([self.np_random])
        self.agents = list(self._keys)
        self._render.on_reset()
        if self.render_mode == "human":
            self._render.render()
        return dict(zip(self._keys, self.core.obs[0])), self._infos()

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, NDArray[np.float32]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Apply one action per agent; see the class docstring for everything returned."""
        if not self.agents:
            raise ResetNeededError(
                "step() called before reset() or after the episode ended; call reset()"
            )
        arr = actions_from_dict(actions, self._keys, self._key_set)
        res = self.core.step(arr[None])
        keys = self._keys
        truncated = bool(res.truncated[0])
        obs = dict(zip(keys, res.obs[0]))
        rew = dict(zip(keys, res.reward[0].tolist()))
        terminations = dict.fromkeys(keys, False)
        truncations = dict.fromkeys(keys, truncated)
        infos = self._infos()
        if truncated:
            self.agents = []
        self._render.on_step()
        if self.render_mode == "human":
            self._render.render()
        return obs, rew, terminations, truncations, infos

    def _infos(self) -> dict[str, dict[str, float | bool]]:
        # flat numbers only: libraries that stack infos into tensors refuse nested dicts
        core = self.core
        columns = [core.terms[k][0].tolist() for k in core.term_names]
        columns.append(core.curve_dist[0].tolist())
        columns.append(core.spring_error()[0].tolist())
        columns.append(core.in_formation()[0].tolist())
        if self._config.spacing is not None:
            columns.append(core.gap_error[0].tolist())
        safety = self._config.safety_filter is not None
        if safety:
            columns.append(core.safety_active[0].tolist())
            columns.append(core.safety_correction[0].tolist())
        swarm = core.formation_info(0)  # swarm-level: the same for every agent
        if self._info_names is None:  # the keys, in this order, are the same every step
            per_robot = ["distance_to_curve", "spring_error", "in_formation"]
            if self._config.spacing is not None:
                per_robot.append("gap_error")
            if safety:
                per_robot += ["safety_active", "safety_correction"]
            terms = tuple(info_key(k) for k in core.term_names)
            self._info_names = (*terms, *per_robot, *swarm)
        names = self._info_names
        same = tuple(swarm.values())
        return {a: dict(zip(names, row + same)) for a, row in zip(self._keys, zip(*columns))}

    def state(self) -> NDArray[np.float32]:
        """Global state ``(N·25 + 1,)``: every robot's observation and ``t / max_cycles``."""
        if not self.core.ready[0]:
            raise ResetNeededError("call reset() before state()")
        return self.core.state_vector()[0]

    def render(self) -> NDArray[np.uint8] | None:
        """``rgb_array``: an ``(H, W, 3)`` uint8 frame; ``human``: draw to the window."""
        return self._render.render()

    def close(self) -> None:
        """Close the render window, if any."""
        self._render.close()


def parallel_env(**kwargs: Any) -> FormationParallelEnv:
    """The ParallelEnv (PettingZoo's module convention); see :class:`FormationParallelEnv`."""
    return FormationParallelEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC version without PettingZoo's order-enforcing wrapper."""
    return parallel_to_aec_wrapper(FormationParallelEnv(**kwargs))


def env(**kwargs: Any) -> AECEnv:
    """The AEC version (``parallel_to_aec`` of :func:`parallel_env`)."""
    return parallel_to_aec(FormationParallelEnv(**kwargs))
