"""What the env wrappers share: action validation, the reset guard and the render hook.

Validation lives here once so that the PettingZoo, Gymnasium and vector envs reject bad
actions with the same messages: NaN/inf, a wrong shape, a missing or unknown agent key
raise :class:`ValueError`; out-of-range values are clipped by the core.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from formation_env.core.sim import FormationCore

__all__ = [
    "RENDER_MODES",
    "RENDER_FPS",
    "ResetNeededError",
    "check_render_mode",
    "actions_from_dict",
    "actions_from_flat",
    "actions_from_batch",
    "check_seed",
    "check_reset_options",
    "CoreRenderer",
]

RENDER_MODES: tuple[str, ...] = ("human", "rgb_array")
#: frames per second of the human window and of the animations (= 1 / dt at the default)
RENDER_FPS: int = 20


class ResetNeededError(ResetNeeded, RuntimeError):
    """Raised when stepping before ``reset()`` or after the episode has ended."""


def check_render_mode(render_mode: str | None, allowed: Sequence[str] = RENDER_MODES) -> str | None:
    """Return ``render_mode`` or raise a ValueError listing the allowed modes."""
    if render_mode is not None and render_mode not in allowed:
        raise ValueError(f"render_mode must be None or one of {list(allowed)}, got {render_mode!r}")
    return render_mode


def check_seed(seed: Any) -> int | None:
    """``seed`` as a Python int (or ``None``), the same rule for every env.

    Why: Gymnasium's seeding takes only a Python ``int``, so ``np.int64(3)`` (what
    ``rng.integers`` returns) would be refused by one env and accepted by another.

    Raises:
        ValueError: a bool, a non-integer or a negative seed.
    """
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


def check_reset_options(
    options: Any, allowed: Sequence[str] = (), *, strict: bool = True
) -> dict[str, Any]:
    """``options`` as a dict; a key the env does not know is refused, never ignored.

    Args:
        options: what ``reset`` was given.
        allowed: the keys the env understands.
        strict: raise on an unknown key. The PettingZoo envs pass ``False`` and warn
            instead: PettingZoo's own conformance tests (``api_test``, ``parallel_api_test``)
            reset with an arbitrary key and expect it to be accepted.

    Raises:
        ValueError: ``options`` is not a mapping, or (``strict``) holds an unknown key.
    """
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(str(k) for k in options if k not in allowed)
    if unknown:
        valid = f"valid options: {sorted(allowed)}" if allowed else "this env takes no options"
        message = f"unknown reset option(s) {unknown}; {valid}"
        if strict:
            raise ValueError(message)
        warnings.warn(message + " (ignored)", UserWarning, stacklevel=3)
    return dict(options)


def _numeric(value: Any, what: str) -> NDArray[np.float64]:
    """``value`` as float64, refusing what is not made of real numbers.

    Why: numpy converts the strings ``"1"`` and drops the imaginary part of complex
    numbers without a word, and ``None`` becomes NaN; none of these is an action.
    """
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} is not numeric: {value!r}") from None
    if raw.dtype.kind not in "iuf":
        raise ValueError(
            f"{what} is not numeric (real numbers only): got dtype {raw.dtype} ({value!r:.80})"
        )
    return np.asarray(raw, dtype=np.float64)


def _finite_or_raise(arr: NDArray[np.float64], where: str) -> None:
    if not np.isfinite(arr).all():
        raise ValueError(f"action {where} contains NaN or inf")


def actions_from_dict(
    actions: Mapping[str, Any], keys: Sequence[str], key_set: frozenset[str]
) -> NDArray[np.float64]:
    """Stack a ``{agent: action (2,)}`` dict into ``(N, 2)``, validating every entry.

    Raises:
        ValueError: not a mapping, a missing or unknown agent, a wrong shape, NaN/inf.
    """
    if not isinstance(actions, Mapping):
        raise ValueError(f"actions must be a dict keyed by agent, got {type(actions).__name__}")
    try:
        rows = [actions[k] for k in keys]
    except KeyError:
        missing = [k for k in keys if k not in actions]
        raise ValueError(f"actions are missing agent(s) {missing}") from None
    if len(actions) != len(keys):
        unknown = sorted(str(k) for k in actions if k not in key_set)
        raise ValueError(f"actions hold unknown agent(s) {unknown}; agents are {list(keys)}")
    try:
        raw = np.array(rows)
    except (TypeError, ValueError):
        raw = None
    if raw is None or raw.shape != (len(keys), 2) or raw.dtype.kind not in "iuf":
        for k, r in zip(keys, rows):
            a = _numeric(r, f"action of {k}")
            if a.shape != (2,):
                raise ValueError(f"action of {k} must have shape (2,), got {a.shape}")
        raise ValueError("actions could not be stacked to (N, 2)")
    arr = raw.astype(np.float64)
    if not np.isfinite(arr).all():
        bad = [k for k, ok in zip(keys, np.isfinite(arr).all(axis=1)) if not ok]
        raise ValueError(f"action of agent(s) {bad} contains NaN or inf")
    return arr


def actions_from_flat(action: Any, n_robots: int) -> NDArray[np.float64]:
    """A centralised action ``(2N,)`` -> ``(N, 2)``, validated."""
    arr = _numeric(action, "action")
    if arr.shape != (2 * n_robots,):
        raise ValueError(f"action must have shape ({2 * n_robots},), got {arr.shape}")
    _finite_or_raise(arr, "")
    return arr.reshape(n_robots, 2)


def actions_from_batch(actions: Any, num_envs: int, n_robots: int) -> NDArray[np.float64]:
    """Batched centralised actions ``(B, 2N)`` -> ``(B, N, 2)``, validated."""
    arr = _numeric(actions, "actions")
    if arr.shape != (num_envs, 2 * n_robots):
        raise ValueError(f"actions must have shape ({num_envs}, {2 * n_robots}), got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.nonzero(~np.isfinite(arr).all(axis=1))[0].tolist()
        raise ValueError(f"actions of sub-env(s) {bad[:10]} contain NaN or inf")
    return arr.reshape(num_envs, n_robots, 2)


class CoreRenderer:
    """Renders swarm ``swarm`` of a core; created lazily so pygame loads only when used.

    Args:
        core: the simulator.
        render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
        swarm: which swarm of the batch to draw.
        width: frame width.
        height: frame height.
    """

    def __init__(
        self,
        core: FormationCore,
        render_mode: str | None,
        swarm: int = 0,
        width: int = 512,
        height: int = 512,
    ) -> None:
        self.core = core
        self.render_mode = render_mode
        self.swarm = swarm
        self.width = width
        self.height = height
        self._renderer: Any = None

    def _get(self) -> Any:
        if self._renderer is None:
            from formation_env.rendering import Renderer

            self._renderer = Renderer(self.width, self.height, fps=RENDER_FPS)
        return self._renderer

    def on_reset(self) -> None:
        """Start the trails at the new positions (only when rendering)."""
        if self.render_mode is None:
            return
        r = self._get()
        cfg = self.core.config
        r.set_scene(self.core.shapes[self.swarm], cfg.spawn.low, cfg.spawn.high,
                    self.core.target_extent())  # fmt: skip
        r.reset_trails(self.core.pose[self.swarm, :, :2].copy())

    def on_step(self) -> None:
        """Extend the trails (only when rendering)."""
        if self.render_mode is None or self._renderer is None:
            return
        self._renderer.push(self.core.pose[self.swarm, :, :2].copy())

    def _draw(self) -> Any:
        r = self._get()
        core = self.core
        b = self.swarm
        cfg = core.config
        if r._background is None:  # rendering without a prior on_reset (mode set late)
            r.set_scene(core.shapes[b], cfg.spawn.low, cfg.spawn.high, core.target_extent())
        nb = core.nb
        ok = np.abs(nb.dist[b] - cfg.d_des) <= cfg.spring_tolerance
        curve = core.target_curve(b) if core.schedule is not None else None
        return r.draw(core.pose[b], nb.index[b], nb.mask[b], ok, cfg.limits.radius,
                      core._unicycle, curve)  # fmt: skip

    def frame(self) -> NDArray[np.uint8]:
        """Draw the current state and return it as ``(H, W, 3)`` uint8 (any render mode)."""
        return self._get().rgb_array(self._draw())

    def render(self) -> NDArray[np.uint8] | None:
        """Gymnasium semantics: an array for ``rgb_array``; ``human`` shows a window, ``None``."""
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if not self.core.ready[self.swarm]:
            raise ResetNeededError("call reset() before render()")
        if self.render_mode == "human":
            self._get().show(self._draw())
            return None
        return self.frame()

    def close(self) -> None:
        """Close the window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; trails restart
        return state
