"""exo_msgs_py."""
