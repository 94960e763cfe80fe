"""The policy interface of the evaluation harness, the floor policies and the spec loader.

Every policy the harness compares — the paper's controller, the floors, a PPO checkpoint —
satisfies the small :class:`Policy` protocol: ``reset(seed)`` at the start of an episode,
then ``act(observations) -> actions`` with both dicts keyed by agent, exactly what a
PettingZoo ``ParallelEnv`` exchanges. Policies that can also act on a whole batch of
swarms at once implement :class:`BatchPolicy` (``reset_batch`` / ``act_batch`` on
``(B, N, obs_dim)`` arrays); the harness then runs all seeds in one batched simulator
instead of one env after another (same records, much faster).

:class:`ArrayPolicy` is the shared base: a subclass writes only the batched
``(B, N, obs_dim) -> (B, N, 2)`` map, and ``act`` packs and unpacks the PettingZoo dicts,
the flat centralised Gymnasium observation ``(N·obs_dim,)`` or a vector env's
``(B, N·obs_dim)``.

Randomness: a policy's Generator is seeded from ``seed`` through a child
``SeedSequence`` (:func:`policy_rng`), so that ``RandomPolicy(seed=s)`` and
``env.reset(seed=s)`` never replay the same random stream.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from formation_env.config import TaskConfig

__all__ = [
    "Policy",
    "BatchPolicy",
    "ArrayPolicy",
    "RandomPolicy",
    "ZeroPolicy",
    "POLICY_NAMES",
    "policy_rng",
    "load_policy_spec",
    "policy_factory",
    "policy_label",
    "split_policy_specs",
]

#: spawn key that separates a policy's random stream from the env's for the same seed
_POLICY_STREAM = 0x706F6C


def policy_rng(seed: int | None) -> np.random.Generator:
    """A Generator for a policy, seeded from ``seed`` (fresh OS entropy when ``None``).

    The child ``SeedSequence(seed, spawn_key=(…,))`` is independent of the env's
    ``SeedSequence(seed)``: a random policy seeded like the episode does not draw the
    numbers that placed the robots.
    """
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(_POLICY_STREAM,)))


@runtime_checkable
class Policy(Protocol):
    """What the harness needs from a policy (PPO checkpoints satisfy it too).

    ``reset(seed)`` is called at the start of every episode, after ``env.reset``;
    ``act`` maps ``{agent: observation (obs_dim,)}`` to ``{agent: action (2,)}`` with
    actions in [−1, 1].
    """

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (clear internal state; reseed if ``seed`` is given)."""
        ...

    def act(
        self, observations: Mapping[str, NDArray[np.float32]]
    ) -> dict[str, NDArray[np.float32]]:
        """One action per agent."""
        ...


@runtime_checkable
class BatchPolicy(Protocol):
    """A policy that acts on B swarms at once (optional; enables the batched harness)."""

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Start B episodes, one per seed (``len(seeds)`` fixes B)."""
        ...

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(B, N, obs_dim)`` observations -> ``(B, N, 2)`` actions in [−1, 1]."""
        ...


class ArrayPolicy:
    """Base class: the dict / flat / batched packing around one batched map.

    Subclasses implement :meth:`reset_batch` and :meth:`act_batch`; ``reset(seed)`` is
    ``reset_batch([seed])``, so one episode and swarm b of a batch behave identically.

    Args:
        env: the env the policy acts in: a PettingZoo ``ParallelEnv`` of this package, the
            centralised Gymnasium env (possibly wrapped) or the native vector env. Only its
            public task spec is read (``config``, ``shape``, ``possible_agents``).

    Raises:
        ValueError: ``env`` has no formation ``TaskConfig`` as ``config``.
    """

    def __init__(self, env: Any) -> None:
        base = getattr(env, "unwrapped", env)  # gymnasium wrappers forward nothing else
        config = getattr(base, "config", None)
        if not isinstance(config, TaskConfig):
            raise ValueError(
                "the policy needs a formation_env environment (with a TaskConfig as .config), "
                f"got {type(env).__name__}"
            )
        self.env = base
        self.config: TaskConfig = config
        self.n_robots: int = config.n_robots
        self.agents: tuple[str, ...] = tuple(getattr(base, "possible_agents", config.agent_ids))

    # ------------------------------------------------------------------ protocol
    def reset(self, seed: int | None = None) -> None:
        """Start a new episode."""
        self.reset_batch([seed])

    def reset_batch(self, seeds: Sequence[int | None]) -> None:  # pragma: no cover - abstract
        """Start ``len(seeds)`` episodes."""
        raise NotImplementedError

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:  # pragma: no cover
        """``(B, N, obs_dim) -> (B, N, 2)``."""
        raise NotImplementedError

    def act(self, observations: Any) -> Any:
        """Actions for a dict of per-agent observations, or for centralised arrays.

        Args:
            observations: ``{agent: (obs_dim,)}`` (PettingZoo), ``(N·obs_dim,)`` (the
                centralised Gymnasium env), ``(B, N·obs_dim)`` (its vector env) or
                ``(B, N, obs_dim)``.

        Returns:
            The same container: ``{agent: (2,)}``, ``(2N,)``, ``(B, 2N)`` or ``(B, N, 2)``,
            float32 in [−1, 1].

        Raises:
            ValueError: missing agents or an observation of the wrong size.
        """
        n = self.n_robots
        if isinstance(observations, Mapping):
            try:
                rows = [observations[a] for a in self.agents]
            except KeyError:
                missing = [a for a in self.agents if a not in observations]
                raise ValueError(f"observations are missing agent(s) {missing}") from None
            obs = np.stack([np.asarray(r, dtype=np.float32) for r in rows])[None]  # (1, N, D)
            out = self.act_batch(obs)[0]  # (N, 2)
            return dict(zip(self.agents, out))
        arr = np.asarray(observations, dtype=np.float32)
        if arr.ndim == 3 and arr.shape[1] == n:
            return self.act_batch(arr)
        if arr.ndim == 1 and arr.size % n == 0:
            return self.act_batch(arr.reshape(1, n, -1)).reshape(2 * n)
        if arr.ndim == 2 and arr.shape[1] % n == 0:
            return self.act_batch(arr.reshape(arr.shape[0], n, -1)).reshape(arr.shape[0], 2 * n)
        raise ValueError(
            f"observations must be a dict keyed by agent, (N·obs_dim,), (B, N·obs_dim) or "
            f"(B, N, obs_dim) with N = {n}; got an array of shape {arr.shape}"
        )


class RandomPolicy(ArrayPolicy):
    """Uniform random actions in [−1, 1]²: the floor every controller must beat.

    Args:
        env: the env it acts in (only the swarm size is read).
        seed: seed of its own Generator (see :func:`policy_rng`); ``reset(seed)``
            reseeds it, ``reset()`` continues the stream.
    """

    def __init__(self, env: Any, seed: int | None = None) -> None:
        super().__init__(env)
        self._rngs = [policy_rng(seed)]

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """One Generator per swarm; ``None`` continues (B = 1) or branches off the stream."""
        seeds = list(seeds)
        if len(seeds) == 1 and seeds[0] is None:
            return
        root = self._rngs[0]
        self._rngs = [
            policy_rng(s) if s is not None else np.random.default_rng(root.integers(2**63))
            for s in seeds
        ]

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(B, N, obs_dim) -> (B, N, 2)`` uniform in [−1, 1]."""
        B = obs.shape[0]
        if B != len(self._rngs):
            if len(self._rngs) != 1:
                raise ValueError(f"reset_batch was given {len(self._rngs)} seeds but B = {B}")
            self._rngs = [self._rngs[0]] + [
                np.random.default_rng(self._rngs[0].integers(2**63)) for _ in range(B - 1)
            ]
        out = [rng.uniform(-1.0, 1.0, size=(self.n_robots, 2)) for rng in self._rngs]
        return np.stack(out).astype(np.float32)  # (B, N, 2)


class ZeroPolicy(ArrayPolicy):
    """All actions zero: the robots stay where they spawned (a floor, deterministic)."""

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Nothing to reset."""

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(B, N, obs_dim) -> (B, N, 2)`` zeros."""
        return np.zeros((obs.shape[0], self.n_robots, 2), dtype=np.float32)


#: policy specs understood by :func:`load_policy_spec` besides ``ppo:PATH``
POLICY_NAMES: tuple[str, ...] = ("analytic", "robust", "random", "zero")
_ALIASES = {"paper": "analytic"}


def load_policy_spec(spec: str, env: Any) -> Any:
    """Build the policy named by a command-line spec for ``env``.

    Args:
        spec: ``analytic`` (alias ``paper``: the printed law with its errata fixed),
            ``robust`` (the robust phase-1 variant), ``random``, ``zero``, or
            ``ppo:PATH`` (a PPO checkpoint; needs the training package) or ``rllib:PATH``
            (an RLlib checkpoint folder of :mod:`formation_env.training.rllib_ppo`; needs
            the rllib extra).
        env: the ParallelEnv the policy will act in.

    Returns:
        A :class:`Policy`.

    Raises:
        ValueError: an unknown spec (the message lists the known ones) or ``ppo:`` without
            a path.
        ImportError: ``ppo:PATH`` while ``formation_env.training.policy.PPOPolicy`` (or
            stable-baselines3) is not installed.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"a policy spec must be a non-empty string, got {spec!r}")
    spec = spec.strip()
    if spec.startswith("ppo:"):
        path = spec[len("ppo:") :]
        if not path:
            raise ValueError("'ppo:' needs a checkpoint path, e.g. ppo:runs/ppo/model.zip")
        try:
            from formation_env.training.policy import PPOPolicy
        except ImportError as exc:
            raise ImportError(
                f"policy {spec!r} needs formation_env.training.policy.PPOPolicy (the PPO adapter "
                "of the "
                'training package) and stable-baselines3: pip install "formation-env[train]" '
                f"({exc})"
            ) from exc
        return PPOPolicy.load(path, env)
    if spec.startswith("rllib:"):
        return _load_rllib(spec, env)
    name = _ALIASES.get(spec, spec)
    if name == "analytic":
        from formation_env.baselines.analytic import AnalyticPolicy

        return AnalyticPolicy(env, mode="paper")
    if name == "robust":
        from formation_env.baselines.analytic import AnalyticPolicy

        return AnalyticPolicy(env, mode="robust")
    if name == "random":
        return RandomPolicy(env)
    if name == "zero":
        return ZeroPolicy(env)
    raise ValueError(
        f"unknown policy {spec!r}; known policies: {', '.join(POLICY_NAMES)}, ppo:PATH"
    )


def _load_rllib(spec: str, env: Any) -> Any:
    """``rllib:PATH``: the shared RLModule of an RLlib checkpoint folder (the rllib extra)."""
    path = spec[len("rllib:") :]
    if not path:
        raise ValueError("'rllib:' needs a checkpoint folder, e.g. rllib:runs/RUN/final")
    try:
        import ray.rllib  # noqa: F401

        from formation_env.training.rllib_policy import RLlibPolicy
    except ImportError as exc:
        raise ImportError(
            f'policy {spec!r} needs RLlib: pip install "formation-env[rllib]" ({exc})'
        ) from None
    return RLlibPolicy(path, env)


def _is_checkpoint_spec(spec: str) -> bool:
    return spec.startswith(("ppo:", "rllib:"))


def policy_factory(spec: str) -> Any:
    """``env -> policy`` for a spec (checked now, so a typo fails before any rollout)."""
    name = _ALIASES.get(spec.strip(), spec.strip()) if isinstance(spec, str) else spec
    if not isinstance(name, str) or not (name in POLICY_NAMES or _is_checkpoint_spec(name)):
        raise ValueError(
            f"unknown policy {spec!r}; known policies: {', '.join(POLICY_NAMES)}, ppo:PATH, "
            "rllib:PATH"
        )

    def factory(env: Any) -> Any:
        return load_policy_spec(spec, env)

    factory.__name__ = f"policy[{spec}]"
    return factory


def policy_label(spec: str) -> str:
    """Short display name of a spec (``ppo:dir/model.zip`` -> ``ppo:model``)."""
    spec = spec.strip()
    if spec.startswith("ppo:"):
        import os

        return "ppo:" + os.path.splitext(os.path.basename(spec[4:].rstrip("/\\")))[0]
    if spec.startswith("rllib:"):  # RUN/final -> rllib:RUN/final (the run names the policy)
        parts = spec[6:].replace("\\", "/").rstrip("/").split("/")
        return "rllib:" + "/".join(parts[-2:])
    return _ALIASES.get(spec, spec)


def split_policy_specs(values: Sequence[str] | str | None) -> list[str]:
    """Flatten repeated and comma-separated ``--policy`` values, keeping order, no repeats.

    A fragment that is neither a known name nor ``ppo:…`` continues the ``ppo:`` path
    before it, so a checkpoint path may contain commas.
    """
    if values is None:
        return []
    if isinstance(values, str):
        values = [values]
    out: list[str] = []
    for v in values:
        parts: list[str] = []
        for frag in v.split(","):
            f = frag.strip()
            known = f in POLICY_NAMES or f in _ALIASES or _is_checkpoint_spec(f)
            if parts and _is_checkpoint_spec(parts[-1]) and not known:
                parts[-1] += "," + frag
            elif f:
                parts.append(f)
        for p in parts:
            if p not in out:
                out.append(p)
    return out
