"""Damaged copies of a shipped checkpoint, for the tests of checkpoint loading."""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["rewrite_zip"]


def rewrite_zip(src: Path, dst: Path, edit: Callable[[dict[str, bytes]], None]) -> Path:
    """A copy of the zip ``src`` at ``dst`` with its members changed in place by ``edit``."""
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    edit(members)
    with zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return dst
