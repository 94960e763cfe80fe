"""``python -m formation_env``: the ``formation-env`` command line."""

from __future__ import annotations

import sys

from formation_env.cli import main

if __name__ == "__main__":
    sys.exit(main())
