"""posenet.metrics."""
