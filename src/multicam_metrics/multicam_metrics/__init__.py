"""multicam_metrics."""
