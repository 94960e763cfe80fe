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
import pickle
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.training.inference import forward_in_fixed_chunks

__all__ = [
    "NORMALIZATION_MEMBER",
    "EXTRA_FEATURES",
    "FINE_SCALE",
    "fine_feature_columns",
    "augment_obs",
    "ObsNormalizer",
    "PPOPolicy",
    "resolve_checkpoint",
    "shipped_checkpoint_dir",
    "is_shipped_name",
    "is_shipped",
    "check_checkpoint",
    "write_extras",
    "read_extras",
    "load_ppo",
    "central_state_dim",
    "pad_state",
]

#: name of the extra zip member with the VecNormalize statistics and the task
NORMALIZATION_MEMBER = "formation_env.json"


#: length scale of the fine distance features (half the curve tolerance)
FINE_SCALE = 0.025
#: names of the features :func:`augment_obs` appends
EXTRA_FEATURES: tuple[str, ...] = ("fine_signed_distance", "fine_F")


def fine_feature_columns() -> tuple[int, int]:
    """The observation columns the fine features are made from: signed distance and F."""
    from formation_env.core.layout import OBS_INDEX

    return OBS_INDEX["signed_distance"].start, OBS_INDEX["F"].start


def augment_obs(obs: NDArray[Any]) -> NDArray[np.float32]:
    """Append fine-scale distance features to raw per-robot observations ``(..., 25)``.

    Why: the env's distance features span the arena (±3A), so after running-std
    normalisation a robot 2 mm from the curve looks almost exactly like one on it, and
    the policy cannot learn the millimetre precision the analytic law reaches.
    ``tanh(d/0.025)`` of the signed distance and of tanh(F/s) resolve the last few
    centimetres (the in-formation tolerance is 0.05) without changing the env.
    """
    x = np.asarray(obs, dtype=np.float32)
    sd_col, f_col = fine_feature_columns()
    sd = x[..., sd_col]
    f = x[..., f_col]
    extra = np.stack([np.tanh(sd / FINE_SCALE), np.tanh(f / FINE_SCALE)], axis=-1).astype(
        np.float32
    )
    return np.concatenate([x, extra], axis=-1)


def central_state_dim(extras: Mapping[str, Any]) -> int:
    """Size of the swarm-state part of a centralised-critic checkpoint's inputs (0: none)."""
    return int((extras.get("central_critic") or {}).get("state_dim", 0))


def pad_state(obs: NDArray[Any], state_dim: int) -> NDArray[np.float32]:
    """Append ``state_dim`` zeros to each observation ``(M, D)``: the swarm-state slot of a
    centralised-critic policy, which only its critic reads (decentralised execution; see
    :mod:`formation_env.training.central_critic`)."""
    x = np.asarray(obs, dtype=np.float32)
    if state_dim <= 0:
        return x
    return np.concatenate([x, np.zeros((*x.shape[:-1], state_dim), np.float32)], axis=-1)


def shipped_checkpoint_dir() -> Path:
    """The folder of the checkpoints shipped as package data."""
    return Path(__file__).resolve().parent / "checkpoints"


def is_shipped_name(path: str | os.PathLike[str]) -> bool:
    """True for a bare name (no folder part) that :func:`resolve_checkpoint` may look up
    among the shipped checkpoints."""
    p = Path(path)
    return p.parent == Path(".") and bool(p.name)


def resolve_checkpoint(path: str | os.PathLike[str]) -> Path:
    """Find a checkpoint: as given, with ``.zip`` added, or, for a bare name, shipped.

    A path with a folder part is taken literally: ``/some/dir/star6.zip`` that does not
    exist is an error, never silently the shipped ``star6.zip``. A bare name
    (``star6``, ``star6.zip``) that is not a file in the current directory resolves to
    the checkpoint shipped as package data, which works from any install; callers report
    that (:func:`is_shipped`).

    Raises:
        FileNotFoundError: no such file (the message lists the shipped names for a bare
            name).
    """
    p = Path(path)
    candidates = [p] if p.suffix == ".zip" else [p, p.with_suffix(".zip")]
    if is_shipped_name(p):
        shipped = shipped_checkpoint_dir() / p.name
        candidates += [shipped] if p.suffix == ".zip" else [shipped, shipped.with_suffix(".zip")]
    for c in candidates:
        if c.is_file():
            return c
    hint = ""
    if is_shipped_name(p):
        names = sorted(q.stem for q in shipped_checkpoint_dir().glob("*.zip"))
        hint = f" (shipped checkpoints: {', '.join(names) or 'none'})"
    raise FileNotFoundError(f"no PPO checkpoint at {os.fspath(path)!r}{hint}")


def is_shipped(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` resolves to a checkpoint shipped with the package."""
    try:
        resolved = resolve_checkpoint(path)
    except FileNotFoundError:
        return False
    return resolved.resolve().parent == shipped_checkpoint_dir()


#: members that PPO saves and A2C (or another algorithm) does not
_PPO_ONLY_KEYS: tuple[str, ...] = ("clip_range", "n_epochs")
#: the robots' action size (forward and turn command)
_ACTION_DIM = 2


def check_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Open a checkpoint and check it is a usable PPO policy, before loading it.

    Why: SB3's loader reports a truncated file as a ``zlib.error`` deep in a traceback,
    loads an A2C zip as PPO without a word, and a wrong statistics file or action size
    only surfaces as a broadcast error at the first step.

    The weights are read too (``torch.load(weights_only=True)`` of every ``.pth`` member,
    when torch is installed): a zip whose CRCs hold but whose ``policy.pth`` is not a
    tensor file otherwise passes here and fails in SB3's loader with a pickle traceback.

    Returns:
        ``{"path", "obs_dim", "action_dim", "extras", "num_timesteps"}``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: ``checkpoint PATH: <problem>`` for a file that is not a zip, is
            corrupt, is not a stable-baselines3 PPO save, has an action size other than 2,
            normalisation statistics of another size than its observations, or weights
            that cannot be read, are not finite, or do not fit its observation and action
            sizes.
    """
    import zlib

    resolved = resolve_checkpoint(path)
    where = f"checkpoint {os.fspath(resolved)}"
    try:
        with zipfile.ZipFile(resolved, "r") as z:
            names = z.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(
                    f"{where}: not a stable-baselines3 save (no 'data' or 'policy.pth' member)"
                )
            bad = z.testzip()
            if bad is not None:
                raise ValueError(f"{where}: corrupt zip (member {bad!r} fails its CRC check)")
            data = json.loads(z.read("data").decode())
            extras = (
                json.loads(z.read(NORMALIZATION_MEMBER).decode())
                if NORMALIZATION_MEMBER in names
                else {}
            )
            weights = {n: z.read(n) for n in names if n.endswith(".pth")}
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise ValueError(f"{where}: not a readable zip (corrupt or truncated: {exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{where}: unreadable metadata ({exc})") from None
    missing = [k for k in _PPO_ONLY_KEYS if k not in data]
    if missing:
        raise ValueError(
            f"{where}: not a PPO checkpoint (no {', '.join(missing)}: saved by another "
            "algorithm, e.g. A2C)"
        )
    act_shape = list(data.get("action_space", {}).get("_shape") or [])
    obs_shape = list(data.get("observation_space", {}).get("_shape") or [])
    if act_shape != [_ACTION_DIM]:
        raise ValueError(
            f"{where}: actions of shape {tuple(act_shape)}, the robots take "
            f"({_ACTION_DIM},) (forward and turn command)"
        )
    if len(obs_shape) != 1:
        raise ValueError(f"{where}: observations of shape {tuple(obs_shape)}, expected 1-dim")
    norm = extras.get("vecnormalize") or {}
    rms = norm.get("obs_rms") if norm.get("norm_obs", False) else None
    if rms is not None:
        sizes = {k: np.asarray(rms.get(k, []), dtype=np.float64).shape for k in ("mean", "var")}
        bad_stats = {k: v for k, v in sizes.items() if v != (obs_shape[0],)}
        if bad_stats:
            got = ", ".join(f"{k} {v}" for k, v in bad_stats.items())
            raise ValueError(
                f"{where}: normalisation statistics of the wrong size ({got}) for "
                f"{obs_shape[0]}-dim observations"
            )
        var = np.asarray(rms["var"], dtype=np.float64)
        if not np.all(np.isfinite(var)) or np.any(var < 0):
            raise ValueError(f"{where}: normalisation variances are negative or not finite")
    # a centralised critic's actor reads the robot's own part only (the state slot is zeros)
    _check_weights(where, weights, int(obs_shape[0]) - central_state_dim(extras))
    steps = data.get("num_timesteps", 0)
    return {
        "path": resolved,
        "obs_dim": int(obs_shape[0]),
        "action_dim": _ACTION_DIM,
        "extras": extras,
        "num_timesteps": int(steps) if isinstance(steps, (int, float)) else 0,
    }


def _check_weights(where: str, members: Mapping[str, bytes], obs_dim: int) -> None:
    """Read every ``.pth`` member as torch would, and check the actor's sizes.

    Why here and not in SB3: its loader unpickles the weights after the model is built,
    and a bad member surfaces as ``UnpicklingError``, a miniz ``RuntimeError`` or a
    broadcast error at the first step, none naming the file.

    Args:
        where: ``checkpoint PATH``, the start of every message.
        members: ``{member name: bytes}`` of the ``.pth`` members.
        obs_dim: the actor's input size the checkpoint's metadata declares (its
            observations, less the swarm-state slot of a centralised critic).

    Raises:
        ValueError: a member is not a readable tensor file, ``policy.pth`` holds no
            tensors, a weight is NaN or infinite, or the actor's first layer does not
            take ``obs_dim`` inputs or its output layer does not give 2 actions.
    """
    try:
        import torch
    except ImportError:  # without torch nothing can load it: the loader says so
        return
    import io

    states: dict[str, Any] = {}
    for name, raw in members.items():
        try:
            states[name] = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises a zoo of types on bad bytes
            detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise ValueError(
                f"{where}: member {name!r} is not a readable weights file "
                f"({type(exc).__name__}{': ' + detail[:120] if detail else ''})"
            ) from None
    policy = states.get("policy.pth")
    tensors = (
        {k: v for k, v in policy.items() if isinstance(v, torch.Tensor)}
        if isinstance(policy, Mapping)
        else {}
    )
    if not tensors:
        raise ValueError(f"{where}: 'policy.pth' holds no weight tensors")
    for key, value in tensors.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise ValueError(f"{where}: weight {key!r} of 'policy.pth' is NaN or infinite")
    hidden = sorted(
        (k for k in tensors if k.startswith("mlp_extractor.policy_net.") and k.endswith("weight")),
        key=lambda k: int(k.split(".")[2]) if k.split(".")[2].isdigit() else 0,
    )
    first = tensors.get(hidden[0] if hidden else "action_net.weight")
    if first is not None and first.ndim == 2 and int(first.shape[1]) != obs_dim:
        raise ValueError(
            f"{where}: the actor's weights take {int(first.shape[1])} inputs, its metadata "
            f"declares {obs_dim}-dim observations for the actor"
        )
    head = tensors.get("action_net.weight")
    if head is not None and head.ndim == 2 and int(head.shape[0]) != _ACTION_DIM:
        raise ValueError(
            f"{where}: the actor's output layer gives {int(head.shape[0])} actions, "
            f"the robots take {_ACTION_DIM}"
        )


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
    """``PPO.load`` on CPU (imports SB3 lazily), after :func:`check_checkpoint`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: ``checkpoint PATH: <problem>`` (see :func:`check_checkpoint`, or SB3
            failing to read the weights).
    """
    from stable_baselines3 import PPO

    resolved = check_checkpoint(path)["path"]
    try:
        return PPO.load(resolved, env=env, device="cpu")
    except (ValueError, RuntimeError, KeyError, EOFError, OSError, pickle.UnpicklingError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"checkpoint {os.fspath(resolved)}: cannot be loaded ({detail})") from exc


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
        #: the checkpoint is one shipped with the package (a bare name was given)
        self.shipped = is_shipped_name(path) and self.path.parent == shipped_checkpoint_dir()
        self.model = load_ppo(self.path)
        self.extras = read_extras(self.path)
        self.normalizer = ObsNormalizer.from_extras(self.extras)
        self.deterministic = deterministic
        self.name = f"ppo:{self.path.stem}"
        self.augment = bool(self.extras.get("extra_features", False))
        #: swarm-state inputs of a centralised critic, filled with zeros (the actor ignores them)
        self.state_dim = central_state_dim(self.extras)
        obs_dim = int(self.model.observation_space.shape[0]) - (
            len(EXTRA_FEATURES) if self.augment else 0
        )
        obs_dim -= self.state_dim
        self.obs_dim = obs_dim
        if env is not None and hasattr(env, "possible_agents"):
            space = env.observation_space(env.possible_agents[0])
            if int(space.shape[0]) != obs_dim:
                raise ValueError(
                    f"checkpoint {os.fspath(self.path)}: expects {obs_dim}-dim observations, "
                    f"the env gives {space.shape}"
                )

    @classmethod
    def load(cls, path: str | os.PathLike[str], env: Any = None) -> PPOPolicy:
        """The hook of ``formation_env.baselines.specs.load_policy_spec("ppo:PATH", env)``."""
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

        Every robot of every swarm goes through the shared actor, in blocks of one fixed
        height (:func:`~formation_env.training.inference.forward_in_fixed_chunks`), so that a
        robot's action does not depend on how many robots share the batch.
        """
        x = np.asarray(obs, dtype=np.float32)
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        if self.augment:
            x = augment_obs(x)
        x = pad_state(x, self.state_dim)
        if self.normalizer is not None:
            x = self.normalizer(x)

        def predict(block: NDArray[np.float32]) -> NDArray[np.float32]:
            return self.model.policy.predict(block, deterministic=self.deterministic)[0]

        actions = forward_in_fixed_chunks(predict, x)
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
