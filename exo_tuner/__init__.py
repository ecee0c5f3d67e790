"""exo_tuner."""
