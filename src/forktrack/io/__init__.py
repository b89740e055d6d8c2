"""Input/output at the edge: CSV logs, run directories, atomic file writes (ROS bags later)."""
