"""multicam_sim."""
