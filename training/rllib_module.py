"""Observation normalisation inside RLlib's PPO module, with statistics the learner keeps.

Why not RLlib's ``MeanStdFilter`` connector: it normalises each episode's newest
observation in a Python loop on every env step (one filter call and one episode write per
robot slot), which tripled the recipe's iteration time on the robot slots of
:mod:`formation_env.training.robot_slots`. Here the normalisation is one tensor operation in
the module's forward pass, and its statistics live in the module as buffers, so they travel
with the weights to every env runner and into every checkpoint: a checkpoint loaded by
:class:`formation_env.training.rllib_policy.RLlibPolicy` normalises exactly as in training.

Which statistics, when (the SB3 recipe's ``VecNormalize`` semantics, made consistent):

- an iteration acts, computes its GAE values and trains with one set of statistics, the
  one its env runners received with the weights;
- :class:`ObsStatsConnector` (a learner connector piece) reads the iteration's raw
  observations once and leaves them untouched; :class:`ObsNormPPOLearner` folds them into
  the statistics *after* the gradient updates, so the next iteration's rollouts and
  updates use the new statistics together.

The normalised input is ``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)``, as
``VecNormalize`` computes it, with the running mean and (population) variance of every
observation seen (Chan et al.'s parallel update, in float64).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from numpy.typing import NDArray
from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core.columns import Columns

from formation_env.training.policy import FINE_SCALE

__all__ = [
    "CLIP",
    "EPSILON",
    "Moments",
    "merge_moments",
    "ObsNormPPOModule",
    "ObsStatsConnector",
    "ObsNormPPOLearner",
]

#: bound of a normalised observation (VecNormalize's ``clip_obs``)
CLIP = 10.0
#: added to the variance before the square root (VecNormalize's ``epsilon``)
EPSILON = 1e-8
#: attribute of the module holding the moments of the batch not yet folded in
_PENDING = "_pending_obs_moments"


class Moments(NamedTuple):
    """Count, mean and sum of squared deviations of a set of observation rows."""

    count: float
    mean: NDArray[np.float64]  # (D,)
    m2: NDArray[np.float64]  # (D,)


def merge_moments(a: Moments, b: Moments) -> Moments:
    """The moments of the union of two sets (Chan, Golub & LeVeque's pairwise update)."""
    n = a.count + b.count
    if n == 0:
        return a
    delta = b.mean - a.mean
    mean = a.mean + delta * (b.count / n)
    m2 = a.m2 + b.m2 + delta**2 * (a.count * b.count / n)
    return Moments(n, mean, m2)


def _moments(rows: NDArray[Any]) -> Moments:
    x = np.asarray(rows, dtype=np.float64)
    mean = x.mean(axis=0)
    return Moments(float(x.shape[0]), mean, ((x - mean) ** 2).sum(axis=0))


class ObsNormPPOModule(DefaultPPOTorchRLModule):
    """RLlib's default PPO module behind a running mean/std normalisation of its input.

    Buffers (in ``state_dict``, so synced and checkpointed with the weights):
    ``obs_count`` (), ``obs_mean`` and ``obs_m2`` (D,) in float64, and the float32
    ``obs_shift`` and ``obs_scale`` (D,) the forward pass uses. With no observation seen
    yet the normalisation is the identity.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        # the networks take the observation and its fine features: RLlib's catalog sizes
        # them from the observation space, so it gets the widened one
        raw = kwargs.get("observation_space")
        config = kwargs.get("model_config")
        columns = list(config.get("fine_feature_columns", [])) if isinstance(config, dict) else []
        if columns and raw is not None:
            dim = int(np.prod(raw.shape)) + len(columns)
            kwargs["observation_space"] = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        super().__init__(*args, **kwargs)
        #: the env's observation space (the module's own includes the fine features)
        self.env_observation_space = raw

    def get_ctor_args_and_kwargs(self) -> Any:
        """The constructor arguments with the env's observation space, so that a module
        rebuilt from a checkpoint widens it once, as this one did."""
        args, kwargs = super().get_ctor_args_and_kwargs()
        return args, {**kwargs, "observation_space": self.env_observation_space}

    def setup(self) -> None:
        self._fine_columns = [int(c) for c in self.model_config.get("fine_feature_columns", [])]
        super().setup()
        dim = int(np.prod(self.observation_space.shape))
        self.register_buffer("obs_count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("obs_mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("obs_m2", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("obs_shift", torch.zeros(dim, dtype=torch.float32))
        self.register_buffer("obs_scale", torch.ones(dim, dtype=torch.float32))
        # moments of the discounted return, for the learner's reward scale
        self.register_buffer("return_count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("return_mean", torch.zeros(1, dtype=torch.float64))
        self.register_buffer("return_m2", torch.zeros(1, dtype=torch.float64))
        if not self.inference_only or hasattr(self, "pi"):
            self._init_like_sb3(float(self.model_config.get("log_std_init", 0.0)))

    def _init_like_sb3(self, log_std_init: float) -> None:
        """Orthogonal weights (gain sqrt 2 in the hidden layers, 0.01 for the action mean,
        1 for the value), zero biases, and the log std at ``log_std_init``: the SB3
        recipe's initial policy, whose actions start near 0 with a std of e^log_std_init."""
        with torch.no_grad():
            for name, param in self.named_parameters():
                if name.endswith("bias"):
                    param.zero_()
                elif name.endswith("weight"):
                    gain = (
                        0.01
                        if name.startswith("pi.")
                        else 1.0
                        if name.startswith("vf.")
                        else 2**0.5
                    )
                    torch.nn.init.orthogonal_(param, gain=gain)
                elif name.endswith("log_std"):
                    param.fill_(log_std_init)

    def moments(self) -> Moments:
        """The statistics folded in so far."""
        return Moments(
            float(self.obs_count), self.obs_mean.cpu().numpy(), self.obs_m2.cpu().numpy()
        )

    def fold_in(self, batch: Moments) -> None:
        """Add a batch's moments to the statistics and refresh the shift and scale."""
        total = merge_moments(self.moments(), batch)
        if total.count == 0:
            return
        var = total.m2 / total.count
        with torch.no_grad():
            self.obs_count.fill_(total.count)
            self.obs_mean.copy_(torch.from_numpy(total.mean))
            self.obs_m2.copy_(torch.from_numpy(total.m2))
            self.obs_shift.copy_(torch.from_numpy(total.mean.astype(np.float32)))
            self.obs_scale.copy_(
                torch.from_numpy((1.0 / np.sqrt(var + EPSILON)).astype(np.float32))
            )

    def return_moments(self) -> Moments:
        """The moments of the discounted returns seen so far (learner side)."""
        return Moments(
            float(self.return_count), self.return_mean.cpu().numpy(), self.return_m2.cpu().numpy()
        )

    def fold_in_returns(self, batch: Moments) -> None:
        """Add a batch's discounted-return moments to the statistics."""
        total = merge_moments(self.return_moments(), batch)
        with torch.no_grad():
            self.return_count.fill_(total.count)
            self.return_mean.copy_(torch.from_numpy(np.asarray(total.mean, np.float64)))
            self.return_m2.copy_(torch.from_numpy(np.asarray(total.m2, np.float64)))

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The observation with its fine features appended (``tanh(x / FINE_SCALE)`` of
        the configured columns; :func:`formation_env.training.policy.augment_obs`)."""
        if not self._fine_columns:
            return obs
        fine = torch.tanh(obs[..., self._fine_columns] / FINE_SCALE)
        return torch.cat([obs, fine], dim=-1)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``clip((x - mean) / sqrt(var + eps), -10, 10)`` with the current statistics."""
        if float(self.obs_count) == 0.0 or not self.model_config.get("norm_obs", True):
            return x
        return torch.clamp((x - self.obs_shift) * self.obs_scale, -CLIP, CLIP)

    def _normalized(self, batch: dict[str, Any]) -> dict[str, Any]:
        out = dict(batch)
        out[Columns.OBS] = self.normalize(self.features(batch[Columns.OBS]))
        return out

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        return super()._forward(self._normalized(batch), **kwargs)

    def _forward_train(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        return super()._forward_train(self._normalized(batch), **kwargs)

    def compute_values(self, batch: dict[str, Any], embeddings: Any | None = None) -> Any:
        if embeddings is None:
            batch = self._normalized(batch)
        return super().compute_values(batch, embeddings)


class ObsStatsConnector(ConnectorV2):
    """Learner connector piece: the moments of a train batch's observations.

    It runs last in the learner's pipeline, on the batch PPO trains on, and counts the rows
    of its loss mask only (PPO adds one artificial step per episode chunk to bootstrap the
    value there). It stores the moments on each module that normalises
    (:class:`ObsNormPPOModule`) without changing the batch; :class:`ObsNormPPOLearner`
    folds them in after the update.
    """

    def __call__(
        self,
        *,
        rl_module: Any,
        batch: dict[str, Any],
        episodes: list[Any],
        explore: bool | None = None,
        shared_data: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> Any:
        for key, columns in batch.items():
            module = rl_module[key].unwrapped() if key in rl_module else None
            if not isinstance(module, ObsNormPPOModule) or Columns.OBS not in columns:
                continue
            obs = torch.as_tensor(columns[Columns.OBS])
            mask = columns.get(Columns.LOSS_MASK)
            if mask is not None:
                obs = obs[torch.as_tensor(mask, dtype=torch.bool)]
            with torch.no_grad():
                rows = module.features(obs).cpu().numpy()
            if rows.size:
                setattr(module, _PENDING, _moments(rows.reshape(rows.shape[0], -1)))
        return batch


class RewardScaleConnector(ConnectorV2):
    """Learner connector piece, before GAE: rewards divided by the running std of the
    discounted return, clipped to ±10 (SB3's ``VecNormalize(norm_reward=True)``).

    The return is ``R_t = gamma R_(t-1) + r_t`` along each robot's episode, carried from one
    train batch's chunk of an episode into the next (by episode id), restarting at 0 when
    an episode begins; its moments are kept in the module's ``return_*`` buffers, so they
    are checkpointed with it. The learner alone uses the scale: it changes the value
    targets' units, not the policy's inputs. (A resumed run restarts the carried returns of
    its open episodes at 0.)
    """

    def __init__(self, *args: Any, gamma: float = 0.99, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.gamma = float(gamma)
        self._carried: dict[str, float] = {}

    def __call__(
        self,
        *,
        rl_module: Any,
        batch: dict[str, Any],
        episodes: list[Any],
        explore: bool | None = None,
        shared_data: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> Any:
        from scipy.signal import lfilter

        chunks = list(self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False))
        carried: dict[str, float] = {}
        for key, columns in batch.items():
            module = rl_module[key].unwrapped() if key in rl_module else None
            if not isinstance(module, ObsNormPPOModule) or Columns.REWARDS not in columns:
                continue
            rewards = columns[Columns.REWARDS]
            r = rewards.detach().cpu().numpy() if isinstance(rewards, torch.Tensor) else rewards
            r = np.asarray(r, dtype=np.float64)
            mask = columns.get(Columns.LOSS_MASK)
            real = (
                np.ones(r.shape, bool)
                if mask is None
                else np.asarray(mask.cpu() if isinstance(mask, torch.Tensor) else mask, bool)
            )
            returns = np.empty_like(r)
            start = 0
            for chunk in chunks:
                if chunk.module_id not in (None, key):
                    continue
                stop = start + len(chunk)
                start_ret = self._carried.get(chunk.id_, 0.0)
                rr = r[start:stop]
                ret, _ = lfilter([1.0], [1.0, -self.gamma], rr, zi=[self.gamma * start_ret])
                returns[start:stop] = ret
                if not chunk.is_done and stop > start:
                    carried[chunk.id_] = float(ret[-1])
                start = stop
            if start != r.shape[0]:
                raise ValueError(
                    f"the train batch has {r.shape[0]} rewards but its episodes {start} steps"
                )
            module.fold_in_returns(_moments(returns[real][:, None]))
            var = module.return_moments().m2 / max(module.return_moments().count, 1.0)
            scaled = np.clip(r / np.sqrt(var[0] + EPSILON), -CLIP, CLIP)
            columns[Columns.REWARDS] = (
                torch.as_tensor(scaled, dtype=rewards.dtype, device=rewards.device)
                if isinstance(rewards, torch.Tensor)
                else scaled.astype(np.asarray(rewards).dtype)
            )
        self._carried = carried
        return batch


class ObsNormPPOLearner(PPOTorchLearner):
    """PPO's torch learner that folds a batch's observation moments in after its update."""

    def build(self) -> None:
        super().build()
        from ray.rllib.connectors.learner import GeneralAdvantageEstimation

        if self.config.model_config.get("norm_obs", True):
            self._learner_connector.append(ObsStatsConnector())
        if self.config.model_config.get("norm_reward", False):
            self._learner_connector.insert_before(
                GeneralAdvantageEstimation, RewardScaleConnector(gamma=self.config.gamma)
            )

    def after_gradient_based_update(self, *, timesteps: dict[str, Any]) -> None:
        super().after_gradient_based_update(timesteps=timesteps)
        for module_id in self.module.keys():
            module = self.module[module_id].unwrapped()
            pending = getattr(module, _PENDING, None)
            if isinstance(module, ObsNormPPOModule) and pending is not None:
                module.fold_in(pending)
                setattr(module, _PENDING, None)
