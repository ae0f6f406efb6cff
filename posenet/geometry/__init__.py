"""Geometry core: rotations, similarity fitting, RANSAC, ICP, cameras, boxes and symmetries."""
