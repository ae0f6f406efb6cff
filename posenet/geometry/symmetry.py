"""Object symmetries as data, in the form of BOP's ``models_info.json``.

A symmetry is a set of rigid transforms ``S`` of the object frame that leave the object's
appearance unchanged: the poses ``(R, t)`` and ``(R S_R, R S_t + t)`` cannot be told apart. BOP
stores them in two parts, and so does :class:`Symmetry`:

- ``discrete``: a finite list of 4x4 transforms (the identity is implied, never stored);
- ``continuous``: rotation axes (unit vector plus a point on the axis), about which any angle is a
  symmetry.

Losses, metrics and RANSAC all read the same :class:`Symmetry`: metrics enumerate a
discretisation (:meth:`Symmetry.transforms`), losses pick the symmetric equivalent of the ground
truth closest to the estimate (:func:`closest_symmetric_rotation`, exact for continuous axes).

Convention:
    Units are metres inside posenet. BOP files are in millimetres: :meth:`Symmetry.from_bop` and
    :meth:`Symmetry.to_bop` convert at that boundary only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from posenet.geometry.checks import check_rigid_transform

if TYPE_CHECKING:
    import torch
    from torch import Tensor

# torch is imported inside the tensor functions below: object models carry a Symmetry, and the
# dataset generator's worker processes, which only render, start 2 s sooner without torch.

__all__ = [
    "ContinuousAxis",
    "Symmetry",
    "closest_symmetric_rotation",
    "stack_symmetries",
]

_BOP_MM = 1000.0


@dataclass(frozen=True)
class ContinuousAxis:
    """An axis of continuous rotational symmetry.

    Attributes:
        axis: unit direction of the axis in the object frame, shape (3,).
        offset: a point on the axis in the object frame, metres, shape (3,).
    """

    axis: tuple[float, float, float]
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        axis = np.asarray(self.axis, dtype=np.float64)
        offset = np.asarray(self.offset, dtype=np.float64)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)):
            raise ValueError(f"axis: expected 3 finite numbers, got {self.axis!r}")
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"offset: expected 3 finite numbers, got {self.offset!r}")
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise ValueError(f"axis: expected a non-zero direction, got {self.axis!r}")
        object.__setattr__(self, "axis", tuple(float(v) for v in axis / norm))
        object.__setattr__(self, "offset", tuple(float(v) for v in offset))

    def transform(self, angle: float) -> np.ndarray:
        """The 4x4 rotation by ``angle`` radians about this axis (through ``offset``)."""
        R = _axis_angle_matrix(np.asarray(self.axis), angle)
        o = np.asarray(self.offset)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = o - R @ o
        return T


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


@dataclass(frozen=True, eq=False)
class Symmetry:
    """The symmetry of one object: discrete transforms and continuous axes (BOP's two lists).

    Attributes:
        discrete: rigid transforms of the object frame other than the identity, metres,
            shape (K, 4, 4).
        continuous: axes of continuous rotational symmetry.

    Example:
        >>> Symmetry.about_axis((0.0, 1.0, 0.0)).kind
        'continuous'
    """

    discrete: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    continuous: tuple[ContinuousAxis, ...] = ()

    def __post_init__(self) -> None:
        discrete = np.asarray(self.discrete, dtype=np.float64).reshape(-1, 4, 4)
        kept = []
        for k, T in enumerate(discrete):
            check_rigid_transform(T, f"discrete[{k}]")
            if not np.allclose(T, np.eye(4), atol=1e-9):
                kept.append(T)
        object.__setattr__(self, "discrete", np.array(kept).reshape(-1, 4, 4))
        continuous = tuple(self.continuous)
        for k, c in enumerate(continuous):
            if not isinstance(c, ContinuousAxis):
                raise ValueError(
                    f"continuous[{k}]: expected a ContinuousAxis, got {type(c).__name__}"
                )
        if len(continuous) > 1:
            # Two distinct continuous axes make the object a sphere; BOP has no such object and
            # the closed forms below assume one axis.
            raise ValueError(f"continuous: at most one axis is supported, got {len(continuous)}")
        object.__setattr__(self, "continuous", continuous)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def none(cls) -> Symmetry:
        """No symmetry."""
        return cls()

    @classmethod
    def about_axis(
        cls,
        axis: Sequence[float] = (0.0, 1.0, 0.0),
        offset: Sequence[float] = (0.0, 0.0, 0.0),
        discrete: np.ndarray | None = None,
    ) -> Symmetry:
        """Continuous symmetry about ``axis`` through ``offset`` (metres), plus optional discrete
        transforms (for example the flip of a closed cylinder)."""
        extra = np.zeros((0, 4, 4)) if discrete is None else discrete
        return cls(discrete=extra, continuous=(ContinuousAxis(tuple(axis), tuple(offset)),))

    @classmethod
    def from_dict(cls, info: Mapping[str, Any], unit: float = 1.0) -> Symmetry:
        """Read BOP's keys ``symmetries_discrete`` (row-wise 4x4, 16 numbers each) and
        ``symmetries_continuous`` (``axis``, ``offset``) from ``info``.

        Args:
            info: a models_info.json entry (missing keys mean no symmetry of that kind).
            unit: metres per file unit of the translations (0.001 for BOP's millimetres).
        """
        discrete = []
        for k, values in enumerate(info.get("symmetries_discrete", []) or []):
            arr = np.asarray(values, dtype=np.float64)
            if arr.size != 16:
                raise ValueError(
                    f"symmetries_discrete[{k}]: expected 16 numbers (row-wise 4x4), got {arr.size}"
                )
            T = arr.reshape(4, 4).copy()
            T[:3, 3] *= unit
            discrete.append(T)
        continuous = []
        for k, entry in enumerate(info.get("symmetries_continuous", []) or []):
            if "axis" not in entry:
                raise ValueError(f"symmetries_continuous[{k}]: missing key 'axis'")
            offset = np.asarray(entry.get("offset", [0.0, 0.0, 0.0]), dtype=np.float64) * unit
            continuous.append(ContinuousAxis(tuple(entry["axis"]), tuple(offset)))
        return cls(discrete=np.array(discrete).reshape(-1, 4, 4), continuous=tuple(continuous))

    @classmethod
    def from_bop(cls, info: Mapping[str, Any]) -> Symmetry:
        """Read a BOP models_info.json entry (translations in millimetres)."""
        return cls.from_dict(info, unit=1.0 / _BOP_MM)

    def to_dict(self, unit: float = 1.0) -> dict[str, list]:
        """BOP's two keys, translations divided by ``unit`` metres (1.0: metres, 0.001: mm)."""
        discrete = []
        for T in self.discrete:
            T = T.copy()
            T[:3, 3] /= unit
            discrete.append([float(v) for v in T.reshape(-1)])
        continuous = [
            {"axis": list(c.axis), "offset": [float(v) / unit for v in c.offset]}
            for c in self.continuous
        ]
        return {"symmetries_discrete": discrete, "symmetries_continuous": continuous}

    def to_bop(self) -> dict[str, list]:
        """BOP's two keys with translations in millimetres."""
        return self.to_dict(unit=1.0 / _BOP_MM)

    # ------------------------------------------------------------------ queries
    @property
    def kind(self) -> str:
        """``"none"``, ``"discrete"`` or ``"continuous"`` (continuous wins when both exist)."""
        if self.continuous:
            return "continuous"
        return "discrete" if len(self.discrete) else "none"

    @property
    def axis(self) -> np.ndarray | None:
        """The continuous axis, shape (3,), or None."""
        return np.asarray(self.continuous[0].axis) if self.continuous else None

    def transforms(self, continuous_steps: int = 360) -> np.ndarray:
        """All symmetry transforms, identity first, with continuous axes discretised.

        The set is the product of {identity} plus the discrete transforms with
        ``continuous_steps`` rotations about the continuous axis, as BOP's
        ``get_symmetry_transformations`` does. BOP's own count, ``ceil(pi / max_sym_disc_step)``
        (315 at its default), is :func:`posenet.metrics.bop.bop_symmetry_transforms`.

        Args:
            continuous_steps: number of equally spaced angles in [0, 2 pi) per continuous axis.

        Returns:
            rigid transforms in metres, shape (M, 4, 4).
        """
        if continuous_steps < 1:
            raise ValueError(f"continuous_steps: expected >= 1, got {continuous_steps}")
        base = np.concatenate([np.eye(4)[None], self.discrete], axis=0)
        if not self.continuous:
            return base
        axis = self.continuous[0]
        rot = np.stack(
            [axis.transform(2.0 * math.pi * k / continuous_steps) for k in range(continuous_steps)]
        )
        # S = C @ D: first the discrete transform, then the rotation about the axis.
        return np.einsum("aij,bjk->abik", rot, base).reshape(-1, 4, 4)

    def rotation_candidates(self) -> np.ndarray:
        """Rotation parts of identity plus the discrete transforms, shape (K + 1, 3, 3)."""
        return np.concatenate([np.eye(3)[None], self.discrete[:, :3, :3]], axis=0)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Symmetry):
            return NotImplemented
        # Tolerant comparison: a metres -> millimetres -> metres round trip (to_bop, from_bop)
        # and the re-normalisation of an axis change the last bits.
        return (
            self.discrete.shape == other.discrete.shape
            and np.allclose(self.discrete, other.discrete, atol=1e-9)
            and len(self.continuous) == len(other.continuous)
            and all(
                np.allclose(a.axis, b.axis, atol=1e-9)
                and np.allclose(a.offset, b.offset, atol=1e-9)
                for a, b in zip(self.continuous, other.continuous)
            )
        )

    def __repr__(self) -> str:
        axes = [c.axis for c in self.continuous]
        return f"Symmetry(kind={self.kind!r}, discrete={len(self.discrete)}, continuous={axes})"


def stack_symmetries(
    symmetries: Sequence[Symmetry],
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> tuple[Tensor, Tensor]:
    """Batch the symmetries of several objects for :func:`closest_symmetric_rotation`.

    Args:
        symmetries: one symmetry per batch element.
        dtype: floating-point dtype of the results (None: float32).
        device: device of the results.

    Returns:
        ``axis`` of shape (B, 3) (zero rows where there is no continuous axis) and ``rotations``
        of shape (B, K, 3, 3): identity plus discrete rotations, padded with identities to the
        largest K of the batch.
    """
    import torch

    if len(symmetries) == 0:
        raise ValueError("symmetries: expected at least one Symmetry, got an empty sequence")
    dtype = torch.float32 if dtype is None else dtype
    cands = [s.rotation_candidates() for s in symmetries]
    k_max = max(c.shape[0] for c in cands)
    rotations = np.tile(np.eye(3), (len(cands), k_max, 1, 1))
    axes = np.zeros((len(cands), 3))
    for b, (s, c) in enumerate(zip(symmetries, cands)):
        rotations[b, : c.shape[0]] = c
        if s.axis is not None:
            axes[b] = s.axis
    return (
        torch.as_tensor(axes, dtype=dtype, device=device),
        torch.as_tensor(rotations, dtype=dtype, device=device),
    )


def _skew(v: Tensor) -> Tensor:
    import torch

    zero = torch.zeros_like(v[..., 0])
    x, y, z = v.unbind(-1)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*v.shape[:-1], 3, 3)


def closest_symmetric_rotation(
    R_est: Tensor,
    R_gt: Tensor,
    axis: Tensor | None = None,
    rotations: Tensor | None = None,
) -> Tensor:
    """The symmetric equivalent of the ground truth rotation closest to the estimate.

    Among ``R_gt @ C @ D``, with ``D`` one of ``rotations`` and ``C`` any rotation about
    ``axis`` (object frame), returns the one with the smallest chordal distance to ``R_est``.
    The angle about a continuous axis is found in closed form, so the result is exact and
    differentiable almost everywhere; use it to make losses symmetry aware.

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        axis: continuous axis per element, shape (..., 3), normalised here; zero rows (or None)
            mean none.
        rotations: candidate discrete rotations including the identity, shape (..., K, 3, 3);
            None means the identity only. See :func:`stack_symmetries`.

    Returns:
        the closest symmetric ground truth, shape (..., 3, 3).

    Convention:
        Symmetries act in the object frame: the equivalents of ``R_gt`` are ``R_gt @ S``.
    """
    import torch

    if R_est.shape[-2:] != (3, 3) or R_gt.shape[-2:] != (3, 3):
        raise ValueError(
            "R_est, R_gt: expected shape (..., 3, 3), "
            f"got {tuple(R_est.shape)} and {tuple(R_gt.shape)}"
        )
    batch = torch.broadcast_shapes(R_est.shape[:-2], R_gt.shape[:-2])
    if rotations is None:
        rotations = torch.eye(3, dtype=R_gt.dtype, device=R_gt.device).expand(*batch, 1, 3, 3)
    if rotations.shape[-2:] != (3, 3) or rotations.dim() < 3:
        raise ValueError(f"rotations: expected shape (..., K, 3, 3), got {tuple(rotations.shape)}")
    gt = R_gt.unsqueeze(-3)
    est = R_est.unsqueeze(-3)
    cand = gt @ rotations  # (..., K, 3, 3)
    if axis is not None:
        if axis.shape[-1] != 3:
            raise ValueError(f"axis: expected shape (..., 3), got {tuple(axis.shape)}")
        axis = axis.to(cand)
        norm = axis.norm(dim=-1, keepdim=True)
        a = (axis / norm.clamp_min(torch.finfo(cand.dtype).tiny)).unsqueeze(-2)  # (..., 1, 3)
        has_axis = (norm > 0)[..., None, None]  # (..., 1, 1, 1)
        # ||R_gt C D - R_est||^2 = const - 2 <C, M> with M = R_gt^T R_est D^T, and
        # <M, Rot_a(theta)> = cos(theta) <M, I - a a^T> + sin(theta) <M, [a]x> + <M, a a^T>;
        # the maximiser is theta = atan2(<M, [a]x>, <M, I - a a^T>).
        M = gt.transpose(-1, -2) @ est @ rotations.transpose(-1, -2)
        aat = a.unsqueeze(-1) * a.unsqueeze(-2)
        eye = torch.eye(3, dtype=cand.dtype, device=cand.device)
        K = _skew(a)
        c = (M * (eye - aat)).sum((-1, -2))
        s = (M * K).sum((-1, -2))
        theta = torch.atan2(s, c)[..., None, None]
        rot = torch.cos(theta) * (eye - aat) + torch.sin(theta) * K + aat
        cand = torch.where(has_axis, gt @ rot @ rotations, cand)
    dist = ((cand - est) ** 2).sum((-1, -2))
    best = dist.argmin(dim=-1)
    index = best[..., None, None, None].expand(*best.shape, 1, 3, 3)
    return torch.gather(cand, -3, index).squeeze(-3)
