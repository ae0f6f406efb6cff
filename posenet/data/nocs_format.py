"""The files of the NOCS datasets (Wang et al. 2019): CAMERA and REAL275, their layouts, encodings
and constants, shared by the reader (:mod:`posenet.data.nocs_reader`) and the exporter
(:mod:`posenet.data.nocs_export`).

Layouts, as ``dataset.py`` of hughw19/NOCS_CVPR2019 walks them::

    CAMERA  <root>/{train,val}/{folder:05d}/{image:04d}_*    10 images per folder, 0000-0009
            obj_models/{train,val}/<synset>/<model_id>/model.obj and bbox.txt
    REAL    <root>/real_{train,test}/scene_<k>/{image:04d}_*  as the archives unpack (the
            authors' loader reads the same folders as <root>/{train,test}/scene_<k>)
            obj_models/real_{train,test}/<name>.obj and <name>.txt

``obj_models/`` sits beside the CAMERA and REAL folders. Files of an image::

    _color.png   8-bit colour (BGR on disk, as cv2 writes it)
    _depth.png   REAL: uint16 millimetres. CAMERA: three 8-bit channels; of the array that
                 ``cv2.imread(path, -1)`` returns (BGR order), mm = 256 * channel 1 + channel 2
                 (green the high byte, red the low byte; blue unused); 32001 marks no depth
                 (:data:`CAMERA_NO_DEPTH`, as SPD reads it)
    _mask.png    8-bit instance ids from 1, background 255 (read as channel 2 of the colour
                 image, so grey or colour files both work)
    _coord.png   8-bit NOCS map: R = 255 x, G = 255 y, B = 255 (1 - z), background 0
    _meta.txt    one line per instance, each ending in a newline (the authors' loader drops the
                 last character of every line): REAL ``inst_id class_id name``, CAMERA
                 ``inst_id class_id synset_id model_id``; class 0 marks a background object
    _label.pkl   optional: SPD's (Tian et al. 2020) preprocessed ground truth (see
                 :mod:`posenet.data.nocs_reader`)

Models: ``bbox.txt`` holds two rows of three numbers, the max corner then the min corner of
``model.obj``; CAMERA's ``model.obj`` has z negated against the NOCS frame (the authors' loader
negates it back) and a unit box diagonal. ``<name>.txt`` holds REAL's extents x y z in metres,
and ``<name>.obj`` is in metres. Class ids are NOCS's: 1 bottle, 2 bowl, 3 camera, 4 can,
5 laptop, 6 mug (:data:`posenet.assets.categories.CATEGORIES`).

Convention:
    The coordinate map rounds each channel to the nearest of 256 levels, so decoding it
    (:func:`decode_coord_png`) recovers the float NOCS labels within 0.5 / 255.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CAMERA_IMAGES_PER_FOLDER",
    "CAMERA_K",
    "CAMERA_NO_DEPTH",
    "DISTRACTOR_SYNSET",
    "MASK_BACKGROUND",
    "NOCS_KINDS",
    "REAL_K",
    "SYNSETS",
    "decode_coord_png",
    "decode_depth_png",
    "encode_camera_depth",
    "encode_coord_png",
]

MASK_BACKGROUND = 255
"""Value of the background in a NOCS mask."""

NOCS_KINDS = ("camera", "real")
"""The two NOCS datasets: synthetic CAMERA and real REAL275."""

CAMERA_IMAGES_PER_FOLDER = 10
"""Images per CAMERA folder: the authors' loader derives folder and image as ``i // 10``,
``i % 10``."""

CAMERA_NO_DEPTH = 32001
"""The value of a CAMERA depth PNG (in mm) that marks a pixel without depth."""

CAMERA_K = np.array([[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]])
"""CAMERA's intrinsics (NOCS's detect_eval.py, SPD's preprocessing)."""
CAMERA_K.setflags(write=False)

REAL_K = np.array([[591.0125, 0.0, 322.525], [0.0, 590.16775, 244.11084], [0.0, 0.0, 1.0]])
"""REAL275's intrinsics (NOCS's detect_eval.py, SPD's preprocessing)."""
REAL_K.setflags(write=False)

SYNSETS: dict[str, str] = {
    "bottle": "02876657",
    "bowl": "02880940",
    "camera": "02942699",
    "can": "02946921",
    "laptop": "03642806",
    "mug": "03797390",
}
"""ShapeNet synset of each category: CAMERA's model folders."""

DISTRACTOR_SYNSET = "00000000"
"""The synset folder the exporter writes objects without a category to (one of CAMERA's
distractor synsets)."""


def encode_coord_png(nocs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """NOCS's 8-bit coordinate map.

    Args:
        nocs: (H, W, 3) NOCS coordinates in [0, 1].
        mask: (H, W) instance ids, 0 = background.

    Returns:
        (H, W, 3) uint8 RGB with R = round(255 x), G = round(255 y), B = round(255 (1 - z)) on
        the instances and 0 elsewhere.
    """
    nocs = np.asarray(nocs, dtype=np.float64)
    if nocs.ndim != 3 or nocs.shape[2] != 3 or nocs.shape[:2] != np.shape(mask):
        raise ValueError(
            f"nocs, mask: expected (H, W, 3) and (H, W), got {nocs.shape} and {np.shape(mask)}"
        )
    fg = np.asarray(mask) > 0
    if np.any(~np.isfinite(nocs[fg])) or np.any((nocs[fg] < -1e-6) | (nocs[fg] > 1 + 1e-6)):
        raise ValueError("nocs: expected finite values in [0, 1] on the instances")
    channels = np.stack([nocs[..., 0], nocs[..., 1], 1.0 - nocs[..., 2]], axis=-1)
    out = np.clip(np.rint(channels * 255.0), 0, 255).astype(np.uint8)
    out[~fg] = 0
    return out


def decode_coord_png(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode_coord_png`: (H, W, 3) float32 NOCS, 0 where ``mask == 0``.

    Args:
        image: (H, W, 3) uint8 coordinate map in RGB order (a file read by cv2, reversed).
        mask: (H, W) instance ids, 0 = background.
    """
    image = np.asarray(image, dtype=np.float32) / 255.0
    out = np.stack([image[..., 0], image[..., 1], 1.0 - image[..., 2]], axis=-1)
    out[np.asarray(mask) == 0] = 0
    return out.astype(np.float32)


def encode_camera_depth(depth_mm: np.ndarray) -> np.ndarray:
    """CAMERA's three-channel depth image of a millimetre depth map.

    Args:
        depth_mm: (H, W) uint16 depth in millimetres, 0 = none.

    Returns:
        (H, W, 3) uint8 in cv2's BGR order: channel 0 zero, channel 1 the high byte, channel 2
        the low byte. A depth of exactly :data:`CAMERA_NO_DEPTH` mm, which would read as none,
        is written 1 mm nearer.

    Example:
        >>> encode_camera_depth(np.array([[775]], dtype=np.uint16))[0, 0].tolist()
        [0, 3, 7]
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ValueError(
            f"depth_mm: expected an (H, W) uint16 array, got {depth_mm.dtype} {depth_mm.shape}"
        )
    depth = np.where(depth_mm == CAMERA_NO_DEPTH, CAMERA_NO_DEPTH - 1, depth_mm).astype(np.uint16)
    out = np.zeros((*depth.shape, 3), dtype=np.uint8)
    out[..., 1] = depth >> 8
    out[..., 2] = depth & 0xFF
    return out


def decode_depth_png(image: np.ndarray) -> np.ndarray:
    """Depth in millimetres from a NOCS depth image as ``cv2.imread(path, -1)`` returns it.

    Args:
        image: (H, W) uint16 (REAL), or (H, W, 3 or 4) uint8 (CAMERA's encoding, BGR order).

    Returns:
        (H, W) uint16 millimetres, 0 = none (CAMERA's :data:`CAMERA_NO_DEPTH` included).

    Raises:
        ValueError: any other shape or dtype.

    Example:
        >>> decode_depth_png(np.array([[[0, 3, 7]]], dtype=np.uint8)).tolist()
        [[775]]
    """
    image = np.asarray(image)
    if image.ndim == 2 and image.dtype == np.uint16:
        return image
    if image.ndim == 3 and image.shape[2] in (3, 4) and image.dtype == np.uint8:
        depth = image[..., 1].astype(np.uint16) * np.uint16(256) + image[..., 2]
        return np.where(depth == CAMERA_NO_DEPTH, 0, depth).astype(np.uint16)
    raise ValueError(
        "depth: expected a uint16 (H, W) image (REAL) or an 8-bit three-channel image "
        f"(CAMERA), got {image.dtype} of shape {image.shape}"
    )
