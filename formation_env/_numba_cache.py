"""Keep numba's on-disk cache honest across modules.

Why: numba's ``cache=True`` checks an entry against the modification time of the file
that defines the function only. A kernel that compiles in functions from another module
(the fused step inlines the curve table, the Newton update and the IP block) would keep
serving old machine code after an edit there. This happened once: a stale ``_refine`` in
one cached specialisation made a pickled env differ from its original in the last bit.
"""

from __future__ import annotations

import glob
import os

__all__ = ["drop_stale_cache"]


def drop_stale_cache(module_file: str, *dependencies: str) -> None:
    """Delete the cache index files of ``module_file`` older than any dependency.

    Args:
        module_file: the ``__file__`` of the module whose kernels are cached.
        dependencies: paths of the modules its kernels compile in, relative to the
            package root (``formation_env/``).

    Only the in-tree cache (``__pycache__`` next to the module) is checked; a read-only
    install or a concurrent removal is left alone.
    """
    here = os.path.dirname(os.path.abspath(module_file))
    root = os.path.dirname(os.path.abspath(__file__))
    stem = os.path.splitext(os.path.basename(module_file))[0]
    try:
        newest = max(os.path.getmtime(os.path.join(root, dep)) for dep in dependencies)
        for path in glob.glob(os.path.join(here, "__pycache__", f"{stem}.*.nbi")):
            if os.path.getmtime(path) < newest:
                os.remove(path)
    except OSError:
        pass
