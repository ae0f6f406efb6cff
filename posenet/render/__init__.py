"""posenet.render."""
