"""posenet.assets."""
