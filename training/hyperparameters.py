"""The PPO hyperparameters that both training recipes (SB3 and RLlib) take alike.

Why a dataclass of their own: the two recipes' ``Args`` describe the same loss, discount
and networks; written once here, a default or its help text cannot drift between them.
Each recipe's ``Args`` inherits these fields, and ``training.flags`` reads their
docstrings through the class hierarchy.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PPOHyperparameters"]


@dataclass
class PPOHyperparameters:
    """Discount, advantage, clipping, loss weights and network sizes of a PPO run."""

    gamma: float = 0.98
    """discount (0.98 = a 2.5 s horizon at dt = 0.05)"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_range: float = 0.2
    """PPO clip range"""
    ent_coef: float = 0.0
    """entropy bonus"""
    vf_coef: float = 0.5
    """value loss weight"""
    max_grad_norm: float = 0.5
    """gradient clipping"""
    net_arch: tuple[int, ...] = (64, 64)
    """hidden layers of the actor and of the critic (separate networks)"""
