"""Progress bars that follow tqdm's own rules: off when stderr is not a terminal or
``TQDM_DISABLE=1`` is set.

Why a helper: passing ``disable=False`` (tqdm's default) forces a bar into logs and pipes,
and passing any ``disable=`` value overrides the ``TQDM_DISABLE`` environment variable,
which tqdm reads as the default of that argument. :func:`progress_bar` passes
``disable=None`` (tqdm's terminal detection) unless the variable is set, and
``disable=True`` when the caller asked for no bar.
"""

from __future__ import annotations

import os
from typing import Any

__all__ = ["progress_bar", "progress_kwargs"]


def progress_kwargs(enabled: bool = True) -> dict[str, Any]:
    """The ``disable`` keyword for a tqdm bar the caller wants (``enabled``) or not."""
    if not enabled:
        return {"disable": True}
    if os.environ.get("TQDM_DISABLE") is not None:
        return {}  # tqdm's environment default applies
    return {"disable": None}


def progress_bar(iterable: Any = None, *, enabled: bool = True, **kwargs: Any) -> Any:
    """``tqdm(iterable, **kwargs)`` shown only where tqdm's detection allows it."""
    from tqdm import tqdm

    return tqdm(iterable, **kwargs, **progress_kwargs(enabled))
