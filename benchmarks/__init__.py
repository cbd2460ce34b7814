"""Benchmarks of acrobot_ocp: ``python -m benchmarks`` runs them all and prints one table."""
