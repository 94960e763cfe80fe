"""A training run of a few seconds, for the recipe tests (SB3 and torch must be there)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from formation_env.training.ppo import Args

__all__ = ["tiny_args"]


def tiny_args(tmp_path: Path, **changes: object) -> Args:
    """A run of a few seconds: 4 swarms of 5 robots, 16-step rollouts, no TensorBoard."""
    base = Args(
        task="ellipse5",
        total_timesteps=640,
        seed=3,
        out=str(tmp_path),
        run_name="tiny",
        num_swarms=4,
        train_max_cycles=24,
        n_steps=16,
        batch_size=160,
        n_epochs=2,
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
        tensorboard=False,
        anneal_lr=False,  # SB3 anneals to exactly 0 in a run's last rollout
    )
    return dataclasses.replace(base, **changes)
