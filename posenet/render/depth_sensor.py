"""A structured-light depth sensor model: axial noise growing with depth, dropout at edges.

Convention:
    Depth maps are (H, W) float32 metres with 0 meaning "no measurement". The axial noise
    standard deviation follows the Kinect v1 fit of Nguyen et al. (3DIMPVT 2012),
    ``sigma(z) = sigma_constant + sigma_quadratic * (z - reference_depth)**2``; the defaults are
    their figures (1.2 mm + 1.9 mm/m^2 * (z - 0.4 m)^2). Pixels near depth discontinuities (a jump
    larger than ``edge_threshold`` between 8-neighbours, or a border with no surface) are dropped
    (set to 0) with probability ``edge_dropout`` within ``edge_width`` pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["DepthSensorModel"]


@dataclass(frozen=True)
class DepthSensorModel:
    """Parameters of the depth noise; see the module docstring.

    Attributes:
        sigma_constant: noise standard deviation at ``reference_depth``, metres.
        sigma_quadratic: growth of the standard deviation, metres per square metre.
        reference_depth: depth of the smallest noise, metres.
        edge_threshold: depth jump between neighbouring pixels that counts as an edge, metres.
        edge_width: pixels on each side of an edge that may drop out.
        edge_dropout: probability that such a pixel drops out.
    """

    sigma_constant: float = 0.0012
    sigma_quadratic: float = 0.0019
    reference_depth: float = 0.4
    edge_threshold: float = 0.02
    edge_width: int = 2
    edge_dropout: float = 0.5

    def __post_init__(self) -> None:
        for name in ("sigma_constant", "sigma_quadratic", "reference_depth", "edge_threshold"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite value >= 0, got {value}")
        if int(self.edge_width) < 0:
            raise ValueError(f"edge_width: expected >= 0 pixels, got {self.edge_width}")
        if not 0 <= float(self.edge_dropout) <= 1:
            raise ValueError(
                f"edge_dropout: expected a probability in [0, 1], got {self.edge_dropout}"
            )

    def sigma(self, depth: np.ndarray) -> np.ndarray:
        """Axial noise standard deviation (...) for depths (...), metres."""
        depth = np.asarray(depth, dtype=np.float32)
        return self.sigma_constant + self.sigma_quadratic * (depth - self.reference_depth) ** 2

    def edges(self, depth: np.ndarray) -> np.ndarray:
        """(H, W) bool: pixels within ``edge_width`` of a depth discontinuity."""
        depth = np.asarray(depth, dtype=np.float32)
        # A missing surface counts as infinitely far, so silhouettes against nothing are edges.
        far = np.where(depth > 0, depth, np.float32(1e6))
        kernel = np.ones((3, 3), np.uint8)
        jump = cv2.dilate(far, kernel) - cv2.erode(far, kernel)
        edge = (jump > self.edge_threshold).astype(np.uint8)
        if self.edge_width > 1:
            size = 2 * (int(self.edge_width) - 1) + 1
            edge = cv2.dilate(edge, np.ones((size, size), np.uint8))
        return edge.astype(bool) & (depth > 0)

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy measurement of a clean depth map.

        Args:
            depth: (H, W) clean depth, metres, 0 where there is no surface.
            rng: random generator.

        Returns:
            (H, W) float32 noisy depth; 0 where there is no surface or a pixel dropped out.
        """
        depth = np.asarray(depth, dtype=np.float32)
        if depth.ndim != 2 or not np.all(np.isfinite(depth)) or np.any(depth < 0):
            raise ValueError(f"depth: expected a finite (H, W) map >= 0, got shape {depth.shape}")
        valid = depth > 0
        noise = rng.standard_normal(depth.shape, dtype=np.float32) * self.sigma(depth)
        noisy = np.where(valid, np.maximum(depth + noise, np.float32(1e-4)), np.float32(0))
        if self.edge_dropout > 0 and self.edge_width > 0:
            drop = self.edges(depth) & (
                rng.random(depth.shape, dtype=np.float32) < self.edge_dropout
            )
            noisy[drop] = 0
        return noisy.astype(np.float32)
