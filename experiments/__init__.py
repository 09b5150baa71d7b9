"""Experiments: the companion's code against the SITL's models (the one place joining the two)."""
