"""A seeded pool of random shapes, built on first use: the default shape sampler.

Why: a random shape costs ~0.2 s to fit (EFD, exact IP, its bars) and its closest-point
grid ~0.7 s more at the first step of an episode, against ~40 ms for a whole 800-step
episode of a fixed shape. Drawing each episode's shape from a fixed pool keeps the task a
random 7-harmonic shape per episode, drawn from the env's ``np_random`` (so seeded runs
repeat), while every shape and its grid are built once per process and then reused.

Pool shape ``i`` is ``random_shape(np.random.default_rng([seed, i]))``: a deterministic
function of the pool's parameters, whatever order the shapes are first drawn in.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from formation_env.shapes.library import check_random_shape_params, random_shape
from formation_env.shapes.shape import Shape

__all__ = ["DEFAULT_POOL_SIZE", "ShapePool", "default_pool", "sample_from_default_pool"]

#: shapes in the default pool: 64 distinct tasks, ~1 minute of building in all, spread
#: over the first few hundred episodes (each shape is built when first drawn)
DEFAULT_POOL_SIZE = 64
_DEFAULT_SEED = 20240607


class ShapePool:
    """``size`` random shapes, each built when first drawn and kept; a callable sampler.

    Args:
        size: number of shapes (≥ 1).
        seed: the pool's seed; shape ``i`` comes from ``default_rng([seed, i])``.
        n_harmonics: harmonics of each shape (as :func:`random_shape`), an integer in
            ``1 .. MAX_HARMONICS``.
        roughness: radial roughness (as :func:`random_shape`), in (0, 1).

    Raises:
        ValueError: a parameter out of range, at construction.

    ``pool(rng)`` draws one index from ``rng`` and returns that shape: use the pool as a
    ``shape_sampler``. It pickles as its parameters (an unpickled pool rebuilds lazily).
    """

    def __init__(
        self,
        size: int = DEFAULT_POOL_SIZE,
        seed: int = _DEFAULT_SEED,
        *,
        n_harmonics: int = 7,
        roughness: float = 0.25,
    ) -> None:
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
            raise ValueError(f"size must be an integer >= 1, got {size!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.size = int(size)
        self.seed = int(seed)
        # checked here, not at the first draw: a pool is built long before it is drawn from
        self.n_harmonics, self.roughness = check_random_shape_params(n_harmonics, roughness)
        self._shapes: dict[int, Shape] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, index: int) -> Shape:
        i = int(index)
        if not 0 <= i < self.size:
            raise IndexError(f"pool index {i} out of range 0..{self.size - 1}")
        shape = self._shapes.get(i)
        if shape is None:
            with self._lock:
                shape = self._shapes.get(i)
                if shape is None:
                    rng = np.random.default_rng([self.seed, i])
                    shape = random_shape(rng, self.n_harmonics, self.roughness)
                    self._shapes[i] = shape
        return shape

    def __call__(self, rng: np.random.Generator) -> Shape:
        """One shape, its index drawn from ``rng`` (one ``integers`` call)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator (e.g. env.np_random)")
        return self[int(rng.integers(self.size))]

    def build_all(self) -> list[Shape]:
        """Build every shape now (e.g. before timing); returns them in index order."""
        return [self[i] for i in range(self.size)]

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild_pool, (self.size, self.seed, self.n_harmonics, self.roughness))

    def __repr__(self) -> str:
        return (
            f"ShapePool(size={self.size}, seed={self.seed}, n_harmonics={self.n_harmonics}, "
            f"built={len(self._shapes)})"
        )


def _rebuild_pool(size: int, seed: int, n_harmonics: int, roughness: float) -> ShapePool:
    if (size, seed, n_harmonics, roughness) == _default_params():
        return default_pool()
    return ShapePool(size, seed, n_harmonics=n_harmonics, roughness=roughness)


def _default_params() -> tuple[int, int, int, float]:
    return (DEFAULT_POOL_SIZE, _DEFAULT_SEED, 7, 0.25)


_DEFAULT: ShapePool | None = None


def default_pool() -> ShapePool:
    """The process-wide pool of 7-harmonic random shapes (shared by every env)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = ShapePool()
    return _DEFAULT


def sample_from_default_pool(rng: np.random.Generator) -> Shape:
    """A shape of :func:`default_pool`, its index drawn from ``rng``."""
    return default_pool()(rng)
