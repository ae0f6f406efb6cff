"""posenet.models."""
