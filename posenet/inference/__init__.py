"""posenet.inference."""
