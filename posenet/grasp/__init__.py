"""posenet.grasp."""
