"""Subcommands of the ``formation-env`` CLI, one module each (see :mod:`formation_env.cli`)."""
