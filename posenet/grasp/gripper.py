"""A parallel-jaw gripper: its dimensions and its collision geometry in the grasp frame.

Convention (grasp frame, as GraspNet-1Billion):
    - x is the approach axis: the gripper moves along +x toward the object.
    - y is the closing axis: the two fingers sit at ``y = -width / 2`` (the "left" finger) and
      ``y = +width / 2`` (the "right" finger) and close toward ``y = 0``.
    - z = x cross y completes a right-handed frame; the fingers' width runs along z.
    - The origin is the grasp centre, midway between the fingers. The fingertips lie at
      ``x = depth``: ``depth`` is how far the fingers reach past the centre.
    - Finger inner faces span ``x`` in ``[x_base, depth]`` with ``x_base = depth - finger_length``
      (fingers of fixed length, the default) or ``x_base = -palm_depth`` when ``palm_depth`` is set
      (GraspNet's evaluation gripper, whose palm stays a fixed distance behind the centre). The
      palm box lies behind ``x_base``.

All lengths are metres.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import trimesh
from torch import Tensor

__all__ = ["BOX_NAMES", "GRIPPER_PRESETS", "ParallelJawGripper", "box_corners"]

BOX_NAMES: tuple[str, str, str] = ("left_finger", "right_finger", "palm")
_CORNER_BITS = np.array([[(k >> axis) & 1 for axis in range(3)] for k in range(8)], dtype=bool)


def box_corners(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The 8 corners of axis-aligned boxes from their bounds (..., 3) -> (..., 8, 3).

    Corner k takes the upper bound along axis a when bit a of k is set (x = bit 0, y = bit 1,
    z = bit 2), so corners k and k | 2**a share an edge along axis a.
    """
    lower, upper = np.asarray(lower), np.asarray(upper)
    return np.where(_CORNER_BITS, upper[..., None, :], lower[..., None, :])


@dataclass(frozen=True)
class ParallelJawGripper:
    """Dimensions of a two-finger parallel-jaw gripper made of three boxes.

    The default approximates a Franka Emika hand (8 cm stroke). The ``"graspnet"`` preset is the
    box gripper of GraspNet-1Billion's evaluation (height 2 cm, palm depth 2 cm, finger width
    1 cm, 10 cm maximum width).

    Attributes:
        max_width: largest opening between the fingers' inner faces.
        finger_length: length of a finger along the approach axis x (used when ``palm_depth`` is
            None).
        finger_width: extent of a finger along z (GraspNet's "height").
        finger_thickness: extent of a finger along the closing axis y (GraspNet's "finger width").
        palm_thickness: extent of the palm along x.
        palm_width: extent of the palm along y; None makes it span the fingers at the current
            opening (``width + 2 finger_thickness``), as GraspNet's box gripper.
        palm_height: extent of the palm along z; None makes it equal to ``finger_width``.
        palm_depth: None for fingers of fixed length; otherwise the distance from the grasp centre
            back to the palm's inner face, the same for every depth (GraspNet's ``depth_base``).
        name: a label stored with annotations.

    Convention:
        See the module docstring for the grasp frame.
    """

    max_width: float = 0.08
    finger_length: float = 0.045
    finger_width: float = 0.02
    finger_thickness: float = 0.01
    palm_thickness: float = 0.02
    palm_width: float | None = 0.20
    palm_height: float | None = 0.06
    palm_depth: float | None = None
    name: str = "franka"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name == "name":
                continue
            value = getattr(self, f.name)
            if value is None and f.name in ("palm_width", "palm_height", "palm_depth"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{f.name}: expected a number in metres, got {value!r}")
            if not np.isfinite(value) or value < 0 or (value == 0 and f.name != "palm_depth"):
                raise ValueError(
                    f"{f.name}: expected a positive finite length in metres, got {value!r}"
                )
            object.__setattr__(self, f.name, float(value))
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        if (
            self.palm_width is not None
            and self.palm_width < self.max_width + 2 * self.finger_thickness
        ):
            raise ValueError(
                f"palm_width: expected at least max_width + 2 finger_thickness = "
                f"{self.max_width + 2 * self.finger_thickness:.4f} m so that the fingers sit "
                f"on the palm, got {self.palm_width}"
            )

    # ------------------------------------------------------------------ construction
    @classmethod
    def field_names(cls) -> list[str]:
        """The names of the configurable fields."""
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_config(
        cls, config: ParallelJawGripper | str | Mapping[str, Any] | None
    ) -> ParallelJawGripper:
        """A gripper from a preset name, a mapping of fields, or an existing gripper.

        Args:
            config: None (the default gripper), a preset name (see ``GRIPPER_PRESETS``), a
                gripper, or a mapping of field names to values; the mapping may hold ``preset``
                to start from a preset and override some of its fields.

        Raises:
            ValueError: unknown preset or field name (the message lists the valid ones), or an
                invalid value.
        """
        if config is None:
            return cls()
        if isinstance(config, ParallelJawGripper):
            return config
        if isinstance(config, str):
            if config not in GRIPPER_PRESETS:
                raise ValueError(
                    f"gripper: unknown preset {config!r}; expected one of {sorted(GRIPPER_PRESETS)}"
                )
            return GRIPPER_PRESETS[config]
        if not isinstance(config, Mapping):
            raise ValueError(
                "gripper: expected a preset name, a mapping or a ParallelJawGripper, "
                f"got {type(config).__name__}"
            )
        values = dict(config)
        base = cls.from_config(values.pop("preset")) if "preset" in values else cls()
        unknown = sorted(set(values) - set(cls.field_names()))
        if unknown:
            raise ValueError(
                f"gripper: unknown field(s) {unknown}; "
                f"valid fields are {cls.field_names() + ['preset']}"
            )
        return dataclasses.replace(base, **values)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-serialisable dict (``from_config`` reads it back)."""
        return dataclasses.asdict(self)

    # ------------------------------------------------------------------ geometry
    def finger_base(self, depths: Tensor) -> Tensor:
        """x coordinate where the fingers meet the palm, for grasp depths (...) -> (...)."""
        if self.palm_depth is None:
            return depths - self.finger_length
        return torch.full_like(depths, -self.palm_depth)

    def box_bounds(self, widths: Tensor, depths: Tensor) -> tuple[Tensor, Tensor]:
        """Axis-aligned bounds, in the grasp frame, of the three collision boxes.

        Args:
            widths: opening between the fingers' inner faces, shape (...).
            depths: grasp depths (fingertips at x = depth), shape (...).

        Returns:
            ``lower`` and ``upper`` corners, each of shape (..., 3, 3): box index (in
            ``BOX_NAMES`` order: left finger, right finger, palm), then x, y, z.
        """
        widths, depths = torch.broadcast_tensors(widths, depths)
        half = 0.5 * widths
        base = self.finger_base(depths)
        t = self.finger_thickness
        h = 0.5 * self.finger_width
        palm_y = (
            half + t if self.palm_width is None else torch.full_like(half, 0.5 * self.palm_width)
        )
        palm_z = h if self.palm_height is None else 0.5 * self.palm_height
        zero = torch.zeros_like(half)

        def corner(x: Tensor, y: Tensor, z: float) -> Tensor:
            return torch.stack([x, y, zero + z], dim=-1)

        lower = torch.stack(
            [
                corner(base, -half - t, -h),
                corner(base, half, -h),
                corner(base - self.palm_thickness, -palm_y, -palm_z),
            ],
            dim=-2,
        )
        upper = torch.stack(
            [
                corner(depths, -half, h),
                corner(depths, half + t, h),
                corner(base, palm_y, palm_z),
            ],
            dim=-2,
        )
        return lower, upper

    def closing_region(self, widths: Tensor, depths: Tensor) -> tuple[Tensor, Tensor]:
        """Bounds of the space swept by the closing fingers (between their inner faces).

        Args:
            widths: openings, shape (...).
            depths: depths, shape (...).

        Returns:
            ``lower`` and ``upper`` corners, each of shape (..., 3), in the grasp frame.
        """
        widths, depths = torch.broadcast_tensors(widths, depths)
        half = 0.5 * widths
        h = torch.full_like(half, 0.5 * self.finger_width)
        lower = torch.stack([self.finger_base(depths), -half, -h], dim=-1)
        upper = torch.stack([depths, half, h], dim=-1)
        return lower, upper

    def boxes(self, width: float, depth: float) -> list[tuple[trimesh.Trimesh, np.ndarray]]:
        """The three collision boxes of one grasp as trimesh boxes.

        Args:
            width: opening between the fingers' inner faces.
            depth: grasp depth.

        Returns:
            ``(box, transform)`` per box in ``BOX_NAMES`` order: a box centred at its own origin
            and the 4x4 transform that places it in the grasp frame.
        """
        lower, upper = self.box_bounds(
            torch.tensor(float(width), dtype=torch.float64),
            torch.tensor(float(depth), dtype=torch.float64),
        )
        result = []
        for lo, hi in zip(lower.numpy(), upper.numpy()):
            transform = np.eye(4)
            transform[:3, 3] = 0.5 * (lo + hi)
            result.append((trimesh.creation.box(extents=hi - lo), transform))
        return result

    def mesh(self, width: float, depth: float) -> trimesh.Trimesh:
        """The gripper as one mesh in the grasp frame (for display)."""
        parts = [box.apply_transform(transform) for box, transform in self.boxes(width, depth)]
        return trimesh.util.concatenate(parts)


GRIPPER_PRESETS: dict[str, ParallelJawGripper] = {
    "franka": ParallelJawGripper(),
    # GraspNet-1Billion's evaluation box gripper: height (z) 2 cm, finger width (y) 1 cm, palm
    # 2 cm behind the grasp centre whatever the depth, palm box 1 cm thick, 10 cm maximum width.
    "graspnet": ParallelJawGripper(
        max_width=0.10,
        finger_length=0.06,
        finger_width=0.02,
        finger_thickness=0.01,
        palm_thickness=0.01,
        palm_width=None,
        palm_height=None,
        palm_depth=0.02,
        name="graspnet",
    ),
}
