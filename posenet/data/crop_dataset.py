"""Object crops for training and evaluation: one item per labelled object of a scene dataset.

Every object of every scene that passes the filters (visible fraction, box size) becomes an item:
a square crop around its visible box (:mod:`posenet.data.crops`), resized to ``crop_size``, with
its labels at the reduced label resolution ``crop_size // label_stride`` (the output resolution
of the dense models) and everything needed to recover and score a pose in the full camera.

Loading a 640x480 scene for each crop would spend most of a CPU's time decoding pixels that the
crop throws away. By default (``cache=True``) the dataset therefore reads each scene once, when
it is first used, and keeps for each object only a region around it, large enough to hold every
jittered crop, at the resolution the crops need; ``cache=False`` builds the region from the scene
for every item instead (large datasets, many loader workers). Crops are then warped out of these
regions: the region's pixel map composed with the crop's (both from
:func:`posenet.geometry.camera.crop_transform`) keeps every crop exactly consistent with its
intrinsics.

Items are dicts of tensors::

    rgb                 (3, S, S) float32 in [0, 1], colour-augmented in training
    mask                (L, L) bool, the object's visible mask
    coords              (3, L, L) float32, object-frame coordinates, metres (0 off the mask)
    points              (3, L, L) float32, camera-frame points of the depth (0 where missing)
    R, t                (3, 3), (3,) float32, the CAD pose, x = R p + t
    K                   (3, 3) float32, the full camera's intrinsics
    K_crop              (3, 3) float32, intrinsics of the label-resolution crop
    box_center, box_size  (2,), () float32, the crop box in the full image, pixels
    class_index         () int64, the category (id - 1) or the object's index
    center, extents, diagonal  (3,), (3,), () float32, the model's bounding box, metres
    model_points        (P, 3) float32, points sampled on the model, metres
    symmetry_axis       (3,) float32, continuous symmetry axis for scoring (0 for none)
    symmetry_rotations  (K, 3, 3) float32, identity + discrete symmetry rotations
    symmetry_transforms (M, 4, 4) float32, symmetry transforms for the losses (identity first)
    scene_id, instance_id, obj_id  () int64, the item's scene and object

Indexing with an int gives the unjittered, unaugmented crop (evaluation); with an ``(index,
seed)`` pair (what :class:`posenet.data.datamodule.MixtureSampler` yields) the crop is jittered
and augmented from that seed, so a sample is the same whatever worker produces it.

:meth:`ObjectCropDataset.detection_crops` crops a scene around a detector's boxes instead
(:class:`posenet.data.bop_detections.Detection`), with the same options and no jitter: a crop
then carries what the detection says (its box, its segmentation as the ``mask``, its class) and
what its class implies (the model's box and symmetry at instance level), and no ground truth:
``R`` and ``t`` are NaN and ``instance_id`` is -1. At category level the instance's box is
unknown, so ``center``, ``extents``, ``diagonal`` and ``model_points`` are NaN and ``obj_id``
is 0; ``detection_index`` is the detection's record index.

Convention:
    A mug whose handle is not visible is symmetric about y for scoring (``symmetry_axis``), as
    the NOCS evaluation does, and for the dense losses (``symmetry_transforms``): its visible
    body fixes the NOCS map only up to a rotation about y, and a loss that asked for one of them
    would teach the network the average of all. ``symmetric_hidden_handle=False`` keeps the
    mug's loss asymmetric.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset, default_collate

from posenet.assets.categories import CATEGORIES, category_id
from posenet.data.augmentation import ColorAugmentation
from posenet.data.bop_detections import Detection
from posenet.data.crops import CropBox, jitter_crop_box, object_crop_box, warp_crop
from posenet.data.scene_format import read_scene_meta, scene_dir
from posenet.geometry.camera import depth_to_point_map
from posenet.geometry.symmetry import Symmetry

__all__ = ["CLASS_KEYS", "DETECTION_IDS", "ObjectCropDataset", "class_index", "collate_crops"]

log = logging.getLogger(__name__)

CLASS_KEYS = ("category", "object")
DETECTION_IDS = ("object", "category")
"""What a detection's ``category_id`` names: an obj_id, or a NOCS category id (1..6)."""
_Y_AXIS = np.array([0.0, 1.0, 0.0])


@dataclass
class _Region:
    """The pixels kept around one object, and what its items need besides them."""

    box: CropBox  # the region in the full image
    nominal: CropBox  # the unjittered crop box
    bbox: tuple[float, float, float, float]
    rgb: np.ndarray  # (Rr, Rr, 3) uint8
    mask: np.ndarray | None  # (Rl, Rl) uint8
    coords: np.ndarray | None  # (Rl, Rl, 3) float32
    points: np.ndarray | None  # (Rl, Rl, 3) float32
    target: dict[str, Tensor]  # the pose, box and symmetry tensors of the item


def _seeded_rng(seed: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), *map(int, keys)]))


def class_index(
    classes: str, obj_id: int | None, category: str | None, object_ids: Sequence[int] | None
) -> int:
    """The model class of an object under a class mapping, as checkpoints record it
    (:meth:`posenet.data.datamodule.PoseDataModule.class_mapping`).

    Args:
        classes: ``"category"``: the class is the object's NOCS category id - 1; ``"object"``:
            the position of its obj_id in ``object_ids``.
        obj_id: the object's model id.
        category: its NOCS category name, or None.
        object_ids: for ``"object"``, the obj_id of each class.

    Raises:
        ValueError: an object without a (known) category under ``"category"``, or an obj_id
            without a class under ``"object"``.

    Example:
        >>> class_index("category", 3, "mug", None), class_index("object", 7, None, [2, 7])
        (5, 1)
    """
    if classes == "category":
        if category is None:
            raise ValueError(
                f"classes: 'category' needs objects with a category, got obj_id {obj_id}"
            )
        return category_id(category) - 1
    known = list(object_ids or ())
    if obj_id is None or int(obj_id) not in known:
        raise ValueError(f"object_ids: obj_id {obj_id} has no class; known obj_ids {known}")
    return known.index(int(obj_id))


class ObjectCropDataset(Dataset):
    """Crops of the labelled objects of a scene dataset.

    Args:
        scenes: a scene dataset (:class:`posenet.data.SceneDataset` or any dataset of items with
            its keys, and a ``models`` dict obj_id -> ObjectModel).
        crop_size: side of the RGB crop, pixels.
        label_stride: input pixels per label pixel (the dense models' output stride).
        padding: crop side over the visible box's larger side.
        scale_jitter: dynamic zoom-in scale jitter (training items only).
        shift_jitter: dynamic zoom-in shift jitter, a fraction of the box (training items only).
        augmentation: colour augmentation of training items; None for none.
        classes: "category" (class = NOCS category id - 1) or "object" (class = position of the
            object's obj_id in ``object_ids``).
        object_ids: the obj_ids with their own class, for ``classes="object"``; None takes the
            sorted obj_ids of ``scenes.models``.
        min_visible_fraction: objects less visible than this are left out.
        min_box_size: objects whose visible box is smaller (pixels, larger side) are left out.
        model_points: points sampled on each model (for the point matching loss).
        symmetry_steps: steps of a continuous symmetry in the loss transforms (6 as NOCS).
        labels: keep mask, coordinates and camera points (dense models); False for RGB only.
        points: keep the camera points of the depth (``points``) without the labels, for
            models that take depth as an input at evaluation; None: as ``labels``.
        symmetric_hidden_handle: loss transforms of a mug without a visible handle are those of
            a symmetry about y (see the module's convention).
        cache: read every scene once and keep each object's region in memory (about 170 KB per
            object at 64 px); False reads the object's scene for every item, for datasets too
            large to keep (the GPU configurations), at the cost of a scene load per item.
    """

    def __init__(
        self,
        scenes: Any,
        crop_size: int = 64,
        label_stride: int = 2,
        padding: float = 1.5,
        scale_jitter: float = 0.25,
        shift_jitter: float = 0.25,
        augmentation: ColorAugmentation | None = None,
        classes: str = "category",
        object_ids: Sequence[int] | None = None,
        min_visible_fraction: float = 0.1,
        min_box_size: float = 8.0,
        model_points: int = 512,
        symmetry_steps: int = 6,
        labels: bool = True,
        cache: bool = True,
        points: bool | None = None,
        symmetric_hidden_handle: bool = True,
    ) -> None:
        if classes not in CLASS_KEYS:
            raise ValueError(
                f"classes: unknown kind {classes!r}; expected one of {list(CLASS_KEYS)}"
            )
        if crop_size < 8 or label_stride < 1 or crop_size % label_stride:
            raise ValueError(
                f"crop_size, label_stride: expected crop_size >= 8 divisible by label_stride >= 1, "
                f"got {crop_size} and {label_stride}"
            )
        if not 0 <= scale_jitter < 1 or shift_jitter < 0:
            raise ValueError(
                "scale_jitter, shift_jitter: expected 0 <= scale < 1 and shift >= 0, "
                f"got {scale_jitter} and {shift_jitter}"
            )
        if model_points < 1 or symmetry_steps < 1:
            raise ValueError(
                "model_points, symmetry_steps: expected >= 1, "
                f"got {model_points} and {symmetry_steps}"
            )
        self.scenes = scenes
        self.crop_size = int(crop_size)
        self.label_size = self.crop_size // int(label_stride)
        self.padding = float(padding)
        self.scale_jitter = float(scale_jitter)
        self.shift_jitter = float(shift_jitter)
        self.augmentation = augmentation
        self.classes = classes
        models = getattr(scenes, "models", None)
        if models is None:
            raise ValueError(
                f"scenes: expected a dataset with a `models` dict, got {type(scenes).__name__}"
            )
        self.models = models
        self.object_ids = sorted(int(i) for i in (object_ids if object_ids is not None else models))
        self.min_visible_fraction = float(min_visible_fraction)
        self.min_box_size = float(min_box_size)
        self.model_points = int(model_points)
        self.symmetry_steps = int(symmetry_steps)
        self.labels = bool(labels)
        self.points = self.labels if points is None else bool(points)
        self.symmetric_hidden_handle = bool(symmetric_hidden_handle)
        self.cache = bool(cache)
        self._index: list[tuple[int, int]] | None = None
        self._regions: list[_Region] | None = None
        self._points_cache: dict[int, Tensor] = {}

    # ------------------------------------------------------------------ building
    def _keep(self, obj: dict) -> bool:
        _, _, w, h = (float(v) for v in obj["bbox_visib"])
        return (
            float(obj.get("visib_fract", 1.0)) >= self.min_visible_fraction
            and w > 0
            and h > 0
            and max(w, h) >= self.min_box_size
        )

    def _scene_objects(self, index: int) -> list[dict]:
        # A native dataset's meta.json lists the objects without decoding any pixel.
        if getattr(self.scenes, "layout", None) == "native":
            directory = scene_dir(self.scenes.root, self.scenes.scene_ids[index])
            return read_scene_meta(directory)["objects"]
        return self.scenes[index]["objects"]

    @property
    def index(self) -> list[tuple[int, int]]:
        """``(scene index, instance_id)`` of every item, in order."""
        if self._index is None:
            start = time.perf_counter()
            if self.cache:
                self._regions = []
                self._index = []
                for scene in range(len(self.scenes)):
                    for instance_id, region in self._scene_regions(scene):
                        self._index.append((scene, instance_id))
                        self._regions.append(region)
            else:
                self._index = [
                    (scene, int(obj["instance_id"]))
                    for scene in range(len(self.scenes))
                    for obj in self._scene_objects(scene)
                    if self._keep(obj)
                ]
            log.info(
                "crops: %d objects from %d scenes of %s in %.1f s (%s)",
                len(self._index),
                len(self.scenes),
                getattr(self.scenes, "root", "memory"),
                time.perf_counter() - start,
                "regions cached" if self.cache else "read per item",
            )
        return self._index

    @property
    def regions(self) -> list[_Region]:
        """The kept region of every item (``cache=True``), read from the scenes on first use."""
        if not self.cache:
            raise ValueError("cache: regions are kept only with cache=True")
        _ = self.index  # builds the index, which reads the regions
        return self._regions

    def __len__(self) -> int:
        return len(self.index)

    def _class_index(self, obj: dict) -> int:
        return class_index(self.classes, obj.get("obj_id"), obj.get("category"), self.object_ids)

    def _region_sizes(self, nominal: CropBox, bbox: Sequence[float]) -> tuple[CropBox, int, int]:
        _, _, w, h = bbox
        # Large enough for the largest jittered crop at the largest shift.
        side = nominal.size * (1.0 + self.scale_jitter) + 2.0 * self.shift_jitter * max(w, h)
        box = CropBox(center=nominal.center, size=side)
        # Pixel density of the smallest (most zoomed-in) crop, so crops never upsample much.
        density = 1.0 / (nominal.size * (1.0 - self.scale_jitter))
        return (
            box,
            max(8, int(np.ceil(side * density * self.crop_size))),
            max(4, int(np.ceil(side * density * self.label_size))),
        )

    def _crop_points(
        self, item: dict, K: np.ndarray, box: Any, label_size: int, cache: dict[str, np.ndarray]
    ) -> np.ndarray | None:
        """The crop of the scene's camera-point map, None when the crops carry no points; the
        map is made once per scene (in ``cache``), when a crop first needs it."""
        if not self.points:
            return None
        if "points" not in cache:
            cache["points"] = np.asarray(
                depth_to_point_map(np.asarray(item["depth"], dtype=np.float32), K),
                dtype=np.float32,
            )
        return warp_crop(cache["points"], box, label_size, nearest=True)

    def _scene_regions(
        self, index: int, instance_id: int | None = None
    ) -> list[tuple[int, _Region]]:
        """The regions of the kept objects of scene ``index`` (or of one instance)."""
        return self._item_regions(self.scenes[index], index, instance_id)

    def _item_regions(
        self, item: dict, index: int, instance_id: int | None = None
    ) -> list[tuple[int, _Region]]:
        K = np.asarray(item["K"], dtype=np.float64)
        mask_image = np.asarray(item["mask"])
        scene_cache: dict[str, np.ndarray] = {}
        regions = []
        for obj in item["objects"]:
            if instance_id is not None and int(obj["instance_id"]) != instance_id:
                continue
            if not self._keep(obj):
                continue
            bbox = tuple(float(v) for v in obj["bbox_visib"])
            nominal = object_crop_box(bbox, self.padding)
            box, rgb_size, label_size = self._region_sizes(nominal, bbox)
            mask = coords = None
            points = self._crop_points(item, K, box, label_size, scene_cache)
            if self.labels:
                visible = (mask_image == int(obj["instance_id"])).astype(np.uint8)
                mask = warp_crop(visible, box, label_size, nearest=True)
                coords = warp_crop(
                    np.asarray(item["coords"], dtype=np.float32), box, label_size, nearest=True
                )
            rgb = warp_crop(np.asarray(item["rgb"], dtype=np.uint8), box, rgb_size, nearest=False)
            target = self._target(obj, K, int(item.get("scene_id", index)))
            regions.append(
                (
                    int(obj["instance_id"]),
                    _Region(box, nominal, bbox, rgb, mask, coords, points, target),
                )
            )
        return regions

    def _target(self, obj: dict, K: np.ndarray, scene_id: int) -> dict[str, Tensor]:
        symmetry: Symmetry = obj.get("symmetry") or Symmetry.none()
        axis = symmetry.axis if symmetry.axis is not None else np.zeros(3)
        loss_symmetry = symmetry
        if obj.get("category") == "mug" and obj.get("handle_visible") is False:
            axis = _Y_AXIS
            if self.symmetric_hidden_handle:
                # The mug's origin lies on its body's axis (DESIGN), so the axis passes through it.
                loss_symmetry = Symmetry.about_axis(_Y_AXIS)
        f32 = torch.float32
        return {
            "R": torch.as_tensor(np.asarray(obj["R"]), dtype=f32).reshape(3, 3),
            "t": torch.as_tensor(np.asarray(obj["t"]), dtype=f32).reshape(3),
            "K": torch.as_tensor(K, dtype=f32),
            "class_index": torch.tensor(self._class_index(obj), dtype=torch.int64),
            "center": torch.as_tensor(np.asarray(obj["center"]), dtype=f32).reshape(3),
            "extents": torch.as_tensor(np.asarray(obj["size"]), dtype=f32).reshape(3),
            "diagonal": torch.tensor(float(obj["scale"]), dtype=f32),
            "symmetry_axis": torch.as_tensor(axis, dtype=f32),
            "symmetry_rotations": torch.as_tensor(symmetry.rotation_candidates(), dtype=f32),
            "symmetry_transforms": torch.as_tensor(
                loss_symmetry.transforms(self.symmetry_steps), dtype=f32
            ),
            "scene_id": torch.tensor(scene_id, dtype=torch.int64),
            "instance_id": torch.tensor(int(obj["instance_id"]), dtype=torch.int64),
            "obj_id": torch.tensor(int(obj["obj_id"]), dtype=torch.int64),
        }

    def _model_points(self, obj_id: int) -> Tensor:
        if obj_id not in self._points_cache:
            if obj_id not in self.models:
                raise ValueError(
                    f"obj_id: no model {obj_id} in the dataset's models {sorted(self.models)}"
                )
            points = self.models[obj_id].sample_points(self.model_points, seed=obj_id)
            self._points_cache[obj_id] = torch.as_tensor(points, dtype=torch.float32)
        return self._points_cache[obj_id]

    # ------------------------------------------------------------------ items
    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Tensor]:
        index, seed = (
            (key, None) if isinstance(key, (int, np.integer)) else (int(key[0]), int(key[1]))
        )
        entries = self.index
        if not 0 <= index < len(entries):
            raise IndexError(f"index: expected 0 <= index < {len(entries)}, got {index}")
        if self.cache:
            region = self._regions[index]
        else:
            scene, instance_id = entries[index]
            region = self._scene_regions(scene, instance_id)[0][1]
        return self._crop(region, index, seed)

    def scene_crops(self, item: dict, index: int = 0) -> list[dict[str, Tensor]]:
        """The unjittered, unaugmented crops of the kept objects of one scene item.

        Evaluation crops each image as it loads it, without indexing the whole dataset; the
        crops equal the dataset's items of that scene.

        Args:
            item: a scene item (the keys of a :class:`posenet.data.SceneDataset` item).
            index: the scene's position in its dataset (its ``scene_id`` when the item has
                none).

        Returns:
            one crop per kept object, in the item's object order.
        """
        return [self._crop(region, index, None) for _, region in self._item_regions(item, index)]

    def detection_crops(
        self, item: dict, index: int, detections: Sequence[Detection], ids: str = "object"
    ) -> list[dict[str, Tensor]]:
        """Unjittered, unaugmented crops of one scene item around detections (module docstring).

        The crop box is made from the detection's visible box
        (:meth:`~posenet.data.bop_detections.Detection.visible_box`: the tight box of its
        segmentation, else its ``bbox``, which BOP defines as the amodal box) as from a
        ground-truth visible box (``padding``); ``min_box_size`` is not applied (the caller
        decides what a too small detection becomes). With ``labels``, the crop's ``mask`` is the
        detection's segmentation; ``coords`` are not given.

        Args:
            item: a scene item (the keys of a :class:`posenet.data.SceneDataset` item).
            index: the scene's position in its dataset (its ``scene_id`` when the item has
                none).
            detections: the image's detections.
            ids: what their ``category_id`` names (:data:`DETECTION_IDS`): ``"object"``, an
                obj_id of ``scenes.models``; ``"category"``, a NOCS category id, which needs
                ``classes="category"``.

        Returns:
            one crop per detection, in order.

        Raises:
            ValueError: an unknown ``ids``, a category id that the class mapping does not know,
                a detection without a segmentation (or one of another size than the image)
                when the crops carry the mask.
        """
        if ids not in DETECTION_IDS:
            raise ValueError(f"ids: unknown kind {ids!r}; expected one of {list(DETECTION_IDS)}")
        K = np.asarray(item["K"], dtype=np.float64)
        image_size = tuple(np.asarray(item["rgb"]).shape[:2])
        scene_id = int(item.get("scene_id", index))
        scene_cache: dict[str, np.ndarray] = {}
        crops = []
        for detection in detections:
            visible = detection.mask()
            where = f"detection {detection.index}"
            if visible is not None and visible.shape != image_size:
                raise ValueError(
                    f"{where}: segmentation size {list(visible.shape)} differs from the "
                    f"image's {list(image_size)}"
                )
            bbox = detection.visible_box(visible)
            nominal = object_crop_box(bbox, self.padding)
            box, rgb_size, label_size = self._region_sizes(nominal, bbox)
            mask = None
            points = self._crop_points(item, K, box, label_size, scene_cache)
            if self.labels:
                if visible is None:
                    raise ValueError(
                        f"{where}: has no segmentation; these crops carry the object's mask"
                    )
                mask = warp_crop(visible.astype(np.uint8), box, label_size, nearest=True)
            rgb = warp_crop(np.asarray(item["rgb"], dtype=np.uint8), box, rgb_size, nearest=False)
            target = self._detection_target(detection, ids, K, scene_id)
            region = _Region(box, nominal, bbox, rgb, mask, None, points, target)
            crops.append(self._crop(region, index, None))
        return crops

    def _detection_target(
        self, detection: Detection, ids: str, K: np.ndarray, scene_id: int
    ) -> dict[str, Tensor]:
        f32, nan = torch.float32, float("nan")
        if ids == "category":
            if self.classes != "category":
                raise ValueError(
                    "ids: detections of NOCS categories need classes='category', got "
                    f"classes={self.classes!r}"
                )
            if detection.category_id not in CATEGORIES:
                raise ValueError(
                    f"detection {detection.index}: category_id {detection.category_id} is no "
                    f"NOCS category id ({sorted(CATEGORIES)})"
                )
            index = class_index(self.classes, None, CATEGORIES[detection.category_id], None)
            obj_id, symmetry = 0, Symmetry.none()
            center = extents = torch.full((3,), nan)
            diagonal = torch.tensor(nan)
            model_points = torch.full((self.model_points, 3), nan)
        else:
            obj_id = detection.category_id
            model = self.models.get(obj_id)
            if model is None:
                raise ValueError(
                    f"detection {detection.index}: category_id {obj_id} names no model of the "
                    f"dataset; known obj_ids {sorted(self.models)}"
                )
            index = self._class_index({"obj_id": obj_id, "category": model.category})
            symmetry = model.symmetry
            center = torch.as_tensor(model.center, dtype=f32)
            extents = torch.as_tensor(model.extents, dtype=f32)
            diagonal = torch.tensor(float(model.diagonal), dtype=f32)
            model_points = self._model_points(obj_id)
        axis = symmetry.axis if symmetry.axis is not None else np.zeros(3)
        return {
            "R": torch.full((3, 3), nan),
            "t": torch.full((3,), nan),
            "K": torch.as_tensor(K, dtype=f32),
            "class_index": torch.tensor(index, dtype=torch.int64),
            "center": center.to(f32),
            "extents": extents.to(f32),
            "diagonal": diagonal.to(f32),
            "symmetry_axis": torch.as_tensor(axis, dtype=f32),
            "symmetry_rotations": torch.as_tensor(symmetry.rotation_candidates(), dtype=f32),
            "symmetry_transforms": torch.as_tensor(
                symmetry.transforms(self.symmetry_steps), dtype=f32
            ),
            "scene_id": torch.tensor(scene_id, dtype=torch.int64),
            "instance_id": torch.tensor(-1, dtype=torch.int64),
            "obj_id": torch.tensor(obj_id, dtype=torch.int64),
            "detection_index": torch.tensor(detection.index, dtype=torch.int64),
            "model_points": model_points,
        }

    def _crop(self, region: _Region, index: int, seed: int | None) -> dict[str, Tensor]:
        box = region.nominal
        if seed is not None:
            box = jitter_crop_box(
                box, region.bbox, _seeded_rng(seed, index), self.scale_jitter, self.shift_jitter
            )
        item = dict(region.target)
        K = region.target["K"].double().numpy()
        rgb = warp_crop(region.rgb, box, self.crop_size, nearest=False, source_box=region.box)
        image = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float() / 255.0
        if seed is not None and self.augmentation is not None:
            image = self.augmentation(image, seed)
        item["rgb"] = image
        item["box_center"] = torch.tensor(box.center, dtype=torch.float32)
        item["box_size"] = torch.tensor(box.size, dtype=torch.float32)
        item["K_crop"] = torch.as_tensor(box.intrinsics(K, self.label_size), dtype=torch.float32)
        if "model_points" not in item:
            item["model_points"] = self._model_points(int(region.target["obj_id"]))
        # A detection's region has a mask (its segmentation) and no coordinates.
        if region.mask is not None:
            mask = warp_crop(region.mask, box, self.label_size, nearest=True, source_box=region.box)
            item["mask"] = torch.from_numpy(mask > 0)
        if region.coords is not None:
            coords = warp_crop(
                region.coords, box, self.label_size, nearest=True, source_box=region.box
            )
            item["coords"] = torch.from_numpy(np.ascontiguousarray(coords)).permute(2, 0, 1)
        if self.points:
            points = warp_crop(
                region.points, box, self.label_size, nearest=True, source_box=region.box
            )
            item["points"] = torch.from_numpy(np.ascontiguousarray(points)).permute(2, 0, 1)
        return item


def _pad_stack(tensors: Sequence[Tensor], size: int) -> Tensor:
    # Pad with identities: a repeated identity candidate never changes a minimum over candidates.
    eye = torch.eye(size, dtype=tensors[0].dtype)
    count = max(t.shape[0] for t in tensors)
    return torch.stack(
        [torch.cat([t, eye.expand(count - t.shape[0], size, size)]) for t in tensors]
    )


def collate_crops(items: Sequence[dict[str, Tensor]]) -> dict[str, Tensor]:
    """Batch crop items: symmetry candidates are padded with identities, the rest stacked."""
    if not items:
        raise ValueError("items: expected at least one item, got none")
    padded = {
        "symmetry_rotations": _pad_stack([item["symmetry_rotations"] for item in items], 3),
        "symmetry_transforms": _pad_stack([item["symmetry_transforms"] for item in items], 4),
    }
    rest = [{k: v for k, v in item.items() if k not in padded} for item in items]
    return {**default_collate(rest), **padded}
