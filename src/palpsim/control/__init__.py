"""Controllers and trajectories."""
