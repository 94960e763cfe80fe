"""Benchmarks of formation_env (run as scripts or through ``formation-env bench``)."""
