"""Atomic result files: a file is either its previous content or the new one, never half.

Why in the library: every writer of results (the CLI's result sets, the formation study,
training checkpoints) must leave ``--out`` complete or untouched, also on Ctrl-C. The
primitives live here once; :mod:`formation_env.cli.commands._io` builds its result sets
on them.
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "deferred_interrupt"]


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Hold Ctrl-C back for the block (a few renames), then raise it.

    Only the main thread can install signal handlers; elsewhere the block runs as is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[Any] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _temp_sibling(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=".part" + path.suffix, dir=path.parent
    )
    os.close(fd)
    # mkstemp makes the file private (0600); the result gets a new file's usual mode
    os.chmod(tmp, 0o666 & ~_umask())
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    The writer writes the temporary file; it becomes ``path`` in one ``os.replace`` (same
    folder, so same file system), so ``path`` is never seen half written. On an error or
    Ctrl-C the temporary file is removed and ``path`` keeps its previous content.
    The temporary name keeps the final extension (writers that choose a format by it).
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_sibling(final)
    try:
        yield tmp
        with deferred_interrupt():
            os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()
