"""posenet: a training framework for 6D object pose and category-level (NOCS) pose and size."""

__version__ = "0.1.0"
