"""exo_ros."""
