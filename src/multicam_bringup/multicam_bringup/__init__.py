"""multicam_bringup."""
