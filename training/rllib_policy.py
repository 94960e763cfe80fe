""":class:`RLlibPolicy`: an RLlib checkpoint (or RLModule) as a policy of the evaluation harness.

``formation-env evaluate --policy rllib:PATH`` loads the shared RLModule of a checkpoint that
:mod:`formation_env.training.rllib_ppo` wrote (``PATH`` is the checkpoint folder, e.g.
``runs/RUN/final``) and runs it through the same harness as every other policy.

Actions are deterministic: the mean of the module's Gaussian (the first half of its
``action_dist_inputs``), clipped to [-1, 1] as the env runners clip them (``clip_actions``).
The module acts on each robot's local observation, so one shared forward (in blocks of one
fixed height, see :mod:`formation_env.training.inference`) serves every robot of every
swarm, and the policy implements the harness's batched protocol (all seeds at once).
Only the RLModule is loaded (no Ray, no env runners): evaluation starts in a second.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.baselines.policies import ArrayPolicy
from formation_env.training.inference import forward_in_fixed_chunks

__all__ = ["RLlibPolicy", "module_path", "read_meta", "check_rllib_checkpoint"]

#: file beside an RLlib checkpoint that records the task, the layout and the module id
META_FILE = "formation_env.json"


def read_meta(checkpoint: str | Path) -> dict[str, Any]:
    """The recipe's record beside an RLlib checkpoint (``{}`` when there is none)."""
    path = Path(checkpoint) / META_FILE
    return json.loads(path.read_text()) if path.is_file() else {}


def module_path(checkpoint: str | Path, policy_id: str | None = None) -> Path:
    """The folder of the shared RLModule inside an RLlib algorithm checkpoint.

    Raises:
        FileNotFoundError: ``checkpoint`` is not an algorithm checkpoint of the recipe.
    """
    root = Path(checkpoint)
    if not (root / "rllib_checkpoint.json").is_file():
        raise FileNotFoundError(f"rllib:{checkpoint} is not an RLlib checkpoint folder")
    if policy_id is None:
        policy_id = str(read_meta(root).get("policy_id", "shared"))
    path = root / "learner_group" / "learner" / "rl_module" / policy_id
    if not path.is_dir():
        raise FileNotFoundError(f"rllib:{checkpoint} has no RLModule {policy_id!r} ({path})")
    return path


def check_rllib_checkpoint(checkpoint: str | Path) -> Path:
    """Refuse a missing or foreign checkpoint before any rollout; the module's folder."""
    return module_path(checkpoint)


class RLlibPolicy(ArrayPolicy):
    """An RLlib RLModule acting for every robot (parameter sharing), deterministically.

    Args:
        module: the torch RLModule (``algo.get_module("shared")``), or a checkpoint folder.
        env: the env it acts in (a ParallelEnv of this package).

    Raises:
        ValueError: the module's observation size differs from the env's.
    """

    def __init__(self, module: Any, env: Any) -> None:
        super().__init__(env)
        if isinstance(module, (str, Path)):
            from ray.rllib.core.rl_module.rl_module import RLModule

            module = RLModule.from_checkpoint(str(module_path(module).resolve()))
        self.module = module
        space = getattr(module, "env_observation_space", None) or getattr(
            module, "observation_space", None
        )
        want = int(np.prod(space.shape)) if space is not None and space.shape else None
        have = int(np.prod(self.env.observation_space(self.agents[0]).shape))
        if want is not None and want != have:
            raise ValueError(
                f"the RLlib policy takes observations of size {want}, the env gives {have}: "
                "it was trained on another task version"
            )

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Deterministic and memoryless: nothing to reset."""

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(B, N, obs_dim) -> (B, N, 2)``: the Gaussian's mean, clipped to [-1, 1]."""
        import torch

        B, N, D = obs.shape

        def dist_inputs(block: NDArray[np.float32]) -> NDArray[np.float32]:
            with torch.no_grad():
                out = self.module.forward_inference({"obs": torch.from_numpy(block)})
            return out["action_dist_inputs"].numpy()

        inputs = forward_in_fixed_chunks(dist_inputs, np.reshape(obs, (B * N, D)))
        mean = inputs[:, : inputs.shape[1] // 2]
        return np.clip(mean, -1.0, 1.0).astype(np.float32).reshape(B, N, -1)
