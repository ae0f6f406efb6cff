"""posenet.data."""
