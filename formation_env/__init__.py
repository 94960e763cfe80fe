"""formation_env: shape formation by swarms of nonholonomic robots.

Implements Esin & Ünel, *Formation control of nonholonomic mobile robots using implicit
polynomials and elliptic Fourier descriptors*, as Gymnasium and PettingZoo environments.

Following PettingZoo's module convention, ``formation_env.parallel_env(**kwargs)`` returns
the ParallelEnv and ``formation_env.env(**kwargs)`` the AEC env. Importing the package
registers every Gymnasium and PettingZoo id of the task registry
(``formation_env/Star6-v1`` ...; listed in :mod:`formation_env.registration`).
"""

from __future__ import annotations

from importlib import metadata
from typing import Any

from formation_env.registration import register_envs

__all__ = [
    "env",
    "parallel_env",
    "raw_env",
    "formation_v0",
    "formation_v1",
    "formation_v2",
    "shapes",
    "warmup",
    "__version__",
]

try:  # the one place the version is written is pyproject.toml
    __version__: str = metadata.version("formation-env")
except metadata.PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"

register_envs()

#: names loaded on first use: the environment modules pull in gymnasium/pettingzoo wrappers
_LAZY_ENV_FUNCTIONS = ("env", "parallel_env", "raw_env")
_LAZY_MODULES = ("formation_v0", "formation_v1", "formation_v2", "shapes")


def __getattr__(name: str) -> Any:
    if name in _LAZY_ENV_FUNCTIONS:
        from formation_env import formation_v0

        return getattr(formation_v0, name)
    if name == "warmup":
        from formation_env.precompile import warmup

        return warmup
    if name in _LAZY_MODULES:
        import importlib

        return importlib.import_module(f"formation_env.{name}")
    raise AttributeError(f"module 'formation_env' has no attribute {name!r}")


def __dir__() -> list[str]:
    # without this, dir() and tab completion would hide the lazily loaded names
    return sorted({*globals(), *_LAZY_ENV_FUNCTIONS, *_LAZY_MODULES, "warmup"})
