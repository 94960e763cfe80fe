"""formation_env: shape formation by swarms of nonholonomic robots.

Implements Esin & Ünel, *Formation control of nonholonomic mobile robots using implicit
polynomials and elliptic Fourier descriptors*, as Gymnasium and PettingZoo environments.

Following PettingZoo's module convention, ``formation_env.parallel_env(**kwargs)`` returns
the ParallelEnv and ``formation_env.env(**kwargs)`` the AEC env. Importing the package
registers the Gymnasium ids (``formation_env/Formation-v0``, ``SingleRobot-v0``,
``Ellipse5-v0``, ``Star6-v0``) and the PettingZoo id.
"""

from __future__ import annotations

from typing import Any

from formation_env.registration import register_envs

__all__ = ["env", "parallel_env", "raw_env", "formation_v0", "shapes", "warmup", "__version__"]

__version__ = "0.1.0"

register_envs()


def __getattr__(name: str) -> Any:
    # the environment modules pull in gymnasium/pettingzoo wrappers: import on first use
    if name in ("env", "parallel_env", "raw_env"):
        from formation_env import formation_v0

        return getattr(formation_v0, name)
    if name == "warmup":
        from formation_env.precompile import warmup

        return warmup
    if name in ("formation_v0", "shapes"):
        import importlib

        return importlib.import_module(f"formation_env.{name}")
    raise AttributeError(f"module 'formation_env' has no attribute {name!r}")
