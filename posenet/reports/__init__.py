"""posenet.reports."""
