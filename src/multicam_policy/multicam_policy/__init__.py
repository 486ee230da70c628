"""multicam_policy."""
