"""formation_env."""
