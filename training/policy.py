"""Checkpoint I/O and :class:`PPOPolicy`, the adapter from a trained PPO to baselines' ``Policy``.

Checkpoint format: a normal stable-baselines3 ``PPO.save`` zip with one extra member,
``formation_env.json``, holding the observation/return normalisation statistics of
``VecNormalize`` and the task the policy was trained on. SB3's loader ignores members it
does not know, so ``PPO.load`` still works on the file, and because the statistics live
*inside* the zip a single file is the whole policy: ``ppo:PATH`` needs nothing beside it.

``PPOPolicy`` satisfies the evaluation harness's protocol (``reset(seed=None)``,
``act(observations: dict) -> dict``): it stacks the per-robot observations, normalises
them with the stored statistics, runs the shared actor once for all robots and returns
one action per agent. It works for any number of robots, because the policy is per robot.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "NORMALIZATION_MEMBER",
    "EXTRA_FEATURES",
    "augment_obs",
    "ObsNormalizer",
    "PPOPolicy",
    "resolve_checkpoint",
    "write_extras",
    "read_extras",
    "load_ppo",
]

#: name of the extra zip member with the VecNormalize statistics and the task
NORMALIZATION_MEMBER = "formation_env.json"


#: length scale of the fine distance features (half the curve tolerance)
_FINE = 0.025
#: names of the features :func:`augment_obs` appends
EXTRA_FEATURES: tuple[str, ...] = ("fine_signed_distance", "fine_F")


def augment_obs(obs: NDArray[Any]) -> NDArray[np.float32]:
    """Append fine-scale distance features to raw per-robot observations ``(..., 25)``.

    Why: the env's distance features span the arena (±3A), so after running-std
    normalisation a robot 2 mm from the curve looks almost exactly like one on it, and
    the policy cannot learn the millimetre precision the analytic law reaches.
    ``tanh(d/0.025)`` of the signed distance and of tanh(F/s) resolve the last few
    centimetres (the in-formation tolerance is 0.05) without changing the env.
    """
    from formation_env.core.layout import OBS_INDEX

    x = np.asarray(obs, dtype=np.float32)
    sd = x[..., OBS_INDEX["signed_distance"].start]
    f = x[..., OBS_INDEX["F"].start]
    extra = np.stack([np.tanh(sd / _FINE), np.tanh(f / _FINE)], axis=-1).astype(np.float32)
    return np.concatenate([x, extra], axis=-1)


def resolve_checkpoint(path: str | os.PathLike[str]) -> Path:
    """Find a checkpoint: as given, with ``.zip`` added, or inside the installed package.

    The shipped checkpoints are package data, so ``training/checkpoints/ellipse5.zip``
    (the path in the docs) also resolves from a fresh install outside the repository.
    """
    p = Path(path)
    candidates = [p, p.with_suffix(".zip")]
    pkg = Path(__file__).resolve().parent
    parts = p.parts
    if "checkpoints" in parts:
        rel = Path(*parts[parts.index("checkpoints") :])
        candidates += [pkg / rel, (pkg / rel).with_suffix(".zip")]
    candidates.append(pkg / "checkpoints" / p.name)
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError(f"no PPO checkpoint at {os.fspath(path)!r}")


def write_extras(path: str | os.PathLike[str], extras: Mapping[str, Any]) -> None:
    """Add (or replace) the ``formation_env.json`` member of an SB3 zip."""
    path = Path(path)
    with zipfile.ZipFile(path, "r") as zin:
        members = {n: zin.read(n) for n in zin.namelist() if n != NORMALIZATION_MEMBER}
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zout:
        for name, data in members.items():
            zout.writestr(name, data)
        zout.writestr(NORMALIZATION_MEMBER, json.dumps(dict(extras), indent=1))
    os.replace(tmp, path)


def read_extras(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``formation_env.json`` member of a checkpoint (``{}`` if it has none)."""
    with zipfile.ZipFile(resolve_checkpoint(path), "r") as z:
        if NORMALIZATION_MEMBER not in z.namelist():
            return {}
        return json.loads(z.read(NORMALIZATION_MEMBER).decode())


class ObsNormalizer:
    """VecNormalize's observation transform, ``clip((x − μ)/sqrt(σ² + ε), ±c)``, without SB3.

    Args:
        mean: running mean ``(obs_dim,)``.
        var: running variance ``(obs_dim,)``.
        clip: clip bound of the normalised observation.
        epsilon: VecNormalize's epsilon.
    """

    def __init__(self, mean: Any, var: Any, clip: float = 10.0, epsilon: float = 1e-8) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        self.clip = float(clip)
        self.epsilon = float(epsilon)

    @classmethod
    def from_extras(cls, extras: Mapping[str, Any]) -> ObsNormalizer | None:
        """Build from a checkpoint's extras; ``None`` when it was trained without norm."""
        norm = extras.get("vecnormalize")
        if not norm or not norm.get("norm_obs", False):
            return None
        rms = norm["obs_rms"]
        return cls(rms["mean"], rms["var"], norm.get("clip_obs", 10.0), norm.get("epsilon", 1e-8))

    def __call__(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        out = (np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(out, -self.clip, self.clip).astype(np.float32)


def load_ppo(path: str | os.PathLike[str], env: Any = None) -> Any:
    """``PPO.load`` on CPU (imports SB3 lazily)."""
    from stable_baselines3 import PPO

    return PPO.load(resolve_checkpoint(path), env=env, device="cpu")


class PPOPolicy:
    """A trained shared PPO policy acting for every robot of a swarm (baselines' ``Policy``).

    Args:
        path: checkpoint zip (see module doc).
        env: the environment it will act in (optional; used to check the observation size).
        deterministic: use the mean action (evaluation) rather than sampling.
    """

    def __init__(
        self, path: str | os.PathLike[str], env: Any = None, deterministic: bool = True
    ) -> None:
        self.path = resolve_checkpoint(path)
        self.model = load_ppo(self.path)
        self.extras = read_extras(self.path)
        self.normalizer = ObsNormalizer.from_extras(self.extras)
        self.deterministic = deterministic
        self.name = f"ppo:{self.path.stem}"
        self.augment = bool(self.extras.get("extra_features", False))
        obs_dim = int(self.model.observation_space.shape[0]) - (
            len(EXTRA_FEATURES) if self.augment else 0
        )
        self.obs_dim = obs_dim
        if env is not None and hasattr(env, "possible_agents"):
            space = env.observation_space(env.possible_agents[0])
            if int(space.shape[0]) != obs_dim:
                raise ValueError(
                    f"checkpoint expects {obs_dim}-dim observations, the env gives {space.shape}"
                )

    @classmethod
    def load(cls, path: str | os.PathLike[str], env: Any = None) -> PPOPolicy:
        """The hook of ``baselines.policies.load_policy_spec("ppo:PATH", env)``."""
        return cls(path, env)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode. The policy is memoryless; ``seed`` only matters when sampling."""
        self.reset_batch([seed])

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Start ``len(seeds)`` episodes (baselines' ``BatchPolicy``); memoryless."""
        first = next((s for s in seeds if s is not None), None)
        if first is not None and not self.deterministic:
            import torch

            torch.manual_seed(int(first))

    def act_batch(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        """Actions ``(..., 2)`` for raw per-robot observations ``(..., OBS_DIM)``.

        Every robot of every swarm goes through the shared actor in one forward pass.
        """
        x = np.asarray(obs, dtype=np.float32)
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        if self.augment:
            x = augment_obs(x)
        if self.normalizer is not None:
            x = self.normalizer(x)
        actions, _ = self.model.policy.predict(x, deterministic=self.deterministic)
        return np.clip(actions, -1.0, 1.0).astype(np.float32).reshape(*lead, 2)

    def act(self, observations: Any) -> Any:
        """Actions for ``{agent: obs}`` (-> ``{agent: (2,)}``) or an array ``(..., OBS_DIM)``.

        Centralised observations ``(N·OBS_DIM,)`` / ``(B, N·OBS_DIM)`` of the Gymnasium
        envs are split into robots and give ``(2N,)`` / ``(B, 2N)``.
        """
        if isinstance(observations, Mapping):
            keys = list(observations)
            if not keys:
                return {}
            acts = self.act_batch(np.stack([np.asarray(observations[k]) for k in keys]))
            return {k: acts[i] for i, k in enumerate(keys)}
        arr = np.asarray(observations, dtype=np.float32)
        d = self.obs_dim
        if arr.shape[-1] == d:
            return self.act_batch(arr)
        if arr.shape[-1] % d == 0:
            lead = arr.shape[:-1]
            out = self.act_batch(arr.reshape(*lead, -1, d))
            return out.reshape(*lead, -1)
        raise ValueError(f"observations must end in a multiple of {d}, got shape {arr.shape}")
