"""Policy specs: the strings that name a policy on the command line (``reference``, ``ppo:PATH``).

Why a module of its own: the harness, ``evaluate``, ``render`` and ``train --resume`` all
accept the same specs and must parse them alike. A spec names either a policy of this
package (``reference``, ``paper``, ``random``, ``zero``) or a checkpoint of a trained one
(``ppo:PATH``, ``rllib:PATH``).

The names are the ones the README, the docs and every printed table use: ``reference`` is
the paper's controller with the robust phase-1 law (and, on the v1 tasks, the ring law
for the spacing); ``paper`` is the same controller with the paper's own phase-1 law. The
former names stay accepted (:data:`POLICY_ALIASES`: ``robust``, ``analytic``, ``auto``) and
resolve to the same policy and the same results row. Checkpoint loaders live in the
training package, which builds on this one, so they are named here by import path
(:data:`PPO_LOADER`, :data:`RLLIB_LOADER`) and imported only when a spec asks for them:
the baselines never import the training code.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any

__all__ = [
    "POLICY_NAMES",
    "POLICY_ALIASES",
    "canonical_policy",
    "PPO_LOADER",
    "RLLIB_LOADER",
    "load_policy_spec",
    "policy_factory",
    "policy_label",
    "split_policy_specs",
]

#: ``module:attribute`` of the class whose ``load(path, env)`` builds a ``ppo:PATH`` policy
PPO_LOADER = "formation_env.training.policy:PPOPolicy"
#: ``module:attribute`` of the class that ``(path, env)`` builds an ``rllib:PATH`` policy
RLLIB_LOADER = "formation_env.training.rllib_policy:RLlibPolicy"
#: the prefixes of checkpoint specs
CHECKPOINT_PREFIXES = ("ppo:", "rllib:")


def _load_attribute(target: str) -> Any:
    """The object named by ``module:attribute`` (raises ImportError if it is missing)."""
    module_name, _, attribute = target.partition(":")
    module = importlib.import_module(module_name)
    try:
        return getattr(module, attribute)
    except AttributeError as exc:
        raise ImportError(f"{module_name} has no {attribute}") from exc


#: policy specs understood by :func:`load_policy_spec` besides ``ppo:PATH``
POLICY_NAMES: tuple[str, ...] = ("reference", "paper", "random", "zero")
#: former names -> current name (still accepted; the results row takes the current name)
POLICY_ALIASES: dict[str, str] = {"robust": "reference", "analytic": "paper", "auto": "reference"}
_ALIASES = POLICY_ALIASES


def canonical_policy(spec: str) -> str:
    """The current name of a policy spec (``robust`` -> ``reference``); others unchanged."""
    text = spec.strip()
    return POLICY_ALIASES.get(text, text)


def load_policy_spec(spec: str, env: Any) -> Any:
    """Build the policy named by a command-line spec for ``env``.

    Args:
        spec: ``reference`` (alias ``robust``: the robust phase-1 law, the reference
            policy), ``paper`` (alias ``analytic``: the printed law with its errata
            fixed), ``random``, ``zero``, or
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
            ppo_policy = _load_attribute(PPO_LOADER)
        except ImportError as exc:
            raise ImportError(
                f"policy {spec!r} needs formation_env.training.policy.PPOPolicy (the PPO adapter "
                "of the "
                'training package) and stable-baselines3: pip install -e ".[train]" in the '
                "repository checkout "
                f"({exc})"
            ) from exc
        return ppo_policy.load(path, env)
    if spec.startswith("rllib:"):
        return _load_rllib(spec, env)
    name = _ALIASES.get(spec, spec)
    if name == "paper":
        from formation_env.baselines.analytic import AnalyticPolicy

        return AnalyticPolicy(env, mode="paper")
    if name == "reference":
        from formation_env.baselines.analytic import AnalyticPolicy

        return AnalyticPolicy(env, mode="robust")
    if name == "random":
        from formation_env.baselines.policies import RandomPolicy

        return RandomPolicy(env)
    if name == "zero":
        from formation_env.baselines.policies import ZeroPolicy

        return ZeroPolicy(env)
    raise ValueError(
        f"unknown policy {spec!r}; known policies: {', '.join(POLICY_NAMES)}, ppo:PATH, rllib:PATH"
    )


def _load_rllib(spec: str, env: Any) -> Any:
    """``rllib:PATH``: the shared RLModule of an RLlib checkpoint folder (the rllib extra)."""
    path = spec[len("rllib:") :]
    if not path:
        raise ValueError("'rllib:' needs a checkpoint folder, e.g. rllib:runs/RUN/final")
    try:
        import ray.rllib  # noqa: F401

        rllib_policy = _load_attribute(RLLIB_LOADER)
    except ImportError as exc:
        raise ImportError(
            f'policy {spec!r} needs RLlib: pip install -e ".[rllib]" in the repository checkout '
            f"({exc})"
        ) from None
    return rllib_policy(path, env)


def _is_checkpoint_spec(spec: str) -> bool:
    return spec.startswith(CHECKPOINT_PREFIXES)


def policy_factory(spec: str) -> Any:
    """``env -> policy`` for a spec (checked now, so a typo fails before any rollout)."""
    name = _ALIASES.get(spec.strip(), spec.strip()) if isinstance(spec, str) else spec
    if not isinstance(name, str) or not (name in POLICY_NAMES or _is_checkpoint_spec(name)):
        raise ValueError(
            f"unknown policy {spec!r}; known policies: {', '.join(POLICY_NAMES)}, ppo:PATH, "
            "rllib:PATH"
        )

    for prefix, example in (("ppo:", "ppo:runs/ppo/model.zip"), ("rllib:", "rllib:runs/RUN/final")):
        if name == prefix:
            raise ValueError(f"{spec!r} needs a checkpoint path, e.g. {example}")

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

    Raises:
        ValueError: an empty name (``""``, ``","``, ``"paper,,reference"``): a caller
            would otherwise fall back to its default policy instead of what was asked.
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
            else:
                raise ValueError(f"policy list {v!r} holds an empty name")
        for p in parts:
            if p not in out:
                out.append(p)
    return out
