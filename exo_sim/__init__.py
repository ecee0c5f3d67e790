"""exo_sim."""
