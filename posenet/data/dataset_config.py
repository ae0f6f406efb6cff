"""The dataset configuration of the generator: parsing, validation and defaults.

A dataset config (``configs/dataset/*.yaml``) has these groups; every key is optional except
``models.source`` and unknown keys are errors (the message lists the valid ones)::

    name            str, recorded in dataset.json
    image_size      [H, W]
    camera          {fx, fy, cx, cy}          OpenCV intrinsics (default: NOCS CAMERA's)
    models          {source, ...}             see posenet.data.model_sources
    scene           SceneSamplerConfig fields (posenet.render.sampler)
    randomization   RandomizationConfig fields (posenet.render.randomization)
    depth_sensor    {enabled, DepthSensorModel fields}  (posenet.render.depth_sensor), off by
                    default
    splits          {train, val, test}        scene fractions, summing to 1
    labels          {handle_min_pixels, handle_min_fraction}
    render          {antialiasing}            "edges" (a blur along the label edges, default) or
                                              "msaa" (pyrender's 4x multisampling, 15 ms more
                                              per 640x480 image); see render_rgb in
                                              posenet.render.renderer
    storage         {png_compression, depth_compression}   zlib level of rgb.png (0-9; 0,
                                              the default, is fastest: 1 makes files 4x smaller
                                              for ~9 ms more per 640x480 image), and whether
                                              to deflate the depth maps (default false)

:meth:`DatasetConfig.to_dict` gives the normalised form that dataset.json records; reading it
back with :meth:`DatasetConfig.from_mapping` gives the same configuration.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posenet.data.model_sources import normalize_models_config
from posenet.data.scene_format import SPLIT_NAMES
from posenet.geometry.camera import DEFAULT_IMAGE_SIZE, DEFAULT_K
from posenet.render.depth_sensor import DepthSensorModel
from posenet.render.randomization import BackgroundImages, RandomizationConfig
from posenet.render.renderer import ANTIALIASING
from posenet.render.sampler import SceneSamplerConfig

__all__ = ["DatasetConfig", "scene_split", "to_plain"]

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0
_GROUPS = (
    "name",
    "image_size",
    "camera",
    "models",
    "scene",
    "randomization",
    "depth_sensor",
    "splits",
    "labels",
    "render",
    "storage",
)


def to_plain(value: Any) -> Any:
    """Containers (OmegaConf included), tuples and numpy values as JSON-ready Python objects."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
    except ImportError:
        pass
    if isinstance(value, Mapping):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def _group(cfg: Mapping, key: str) -> dict:
    value = cfg.get(key) or {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{key}: expected a mapping, got {type(value).__name__}")
    return dict(value)


def _dataclass_from(cls, values: Mapping, group: str, exclude: tuple[str, ...] = ()):
    fields = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(fields) - set(exclude))
    if unknown:
        raise ValueError(
            f"{group}: unknown keys {unknown}; valid keys are {sorted(fields + list(exclude))}"
        )
    kwargs = {k: v for k, v in values.items() if k in fields}
    try:
        return cls(**kwargs)
    except ValueError as err:
        raise ValueError(f"{group}.{err}") from None


def scene_split(index: int, seed: int, fractions: Mapping[str, float]) -> str:
    """The split of scene ``index``: a low-discrepancy sequence, so every prefix of the scenes
    has close to the configured fractions and a scene's split does not depend on num_scenes.

    Args:
        index: scene index >= 0.
        seed: dataset seed (shifts the sequence).
        fractions: ``train``, ``val``, ``test`` fractions summing to 1.
    """
    offset = np.random.SeedSequence([int(seed), 0x5C1]).generate_state(1)[0] / 2.0**32
    u = (index * _GOLDEN + offset) % 1.0
    train, val = fractions["train"], fractions["val"]
    if u < train:
        return "train"
    return "val" if u < train + val else "test"


@dataclass
class DatasetConfig:
    """A validated dataset configuration (see the module docstring for the groups).

    Attributes:
        name: dataset name.
        image_size: (H, W).
        K: (3, 3) OpenCV intrinsics.
        models: the model source mapping (validated by posenet.data.model_sources).
        scene: layout parameters.
        randomization: appearance ranges.
        depth_sensor: the sensor model, or None when off.
        splits: scene fractions per split.
        handle_min_pixels, handle_min_fraction: the mug handle-visibility rule.
        antialiasing: ``"msaa"`` or ``"edges"``, see posenet.render.renderer.
        png_compression: zlib level of rgb.png.
        depth_compression: whether depth maps are deflated in labels.npz.
    """

    name: str
    image_size: tuple[int, int]
    K: np.ndarray
    models: dict[str, Any]
    scene: SceneSamplerConfig
    randomization: RandomizationConfig
    depth_sensor: DepthSensorModel | None
    splits: dict[str, float]
    handle_min_pixels: int
    handle_min_fraction: float
    antialiasing: str
    png_compression: int
    depth_compression: bool

    @classmethod
    def from_mapping(cls, cfg: Mapping) -> DatasetConfig:
        """Validate a dataset config mapping (a dict or an OmegaConf DictConfig)."""
        cfg = to_plain(cfg)
        if not isinstance(cfg, Mapping):
            raise ValueError(f"config: expected a mapping, got {type(cfg).__name__}")
        unknown = sorted(set(cfg) - set(_GROUPS))
        if unknown:
            raise ValueError(f"config: unknown keys {unknown}; valid keys are {sorted(_GROUPS)}")
        size = cfg.get("image_size", list(DEFAULT_IMAGE_SIZE))
        if not (
            isinstance(size, (list, tuple))
            and len(size) == 2
            and all(isinstance(v, int) and v >= 8 for v in size)
        ):
            raise ValueError(f"image_size: expected [H, W] with integers >= 8, got {size!r}")
        camera = _group(cfg, "camera")
        unknown = sorted(set(camera) - {"fx", "fy", "cx", "cy"})
        if unknown:
            raise ValueError(
                f"camera: unknown keys {unknown}; valid keys are ['cx', 'cy', 'fx', 'fy']"
            )
        fx = float(camera.get("fx", DEFAULT_K[0, 0]))
        fy = float(camera.get("fy", DEFAULT_K[1, 1]))
        cx = float(camera.get("cx", (size[1] - 1) / 2))
        cy = float(camera.get("cy", (size[0] - 1) / 2))
        if not (fx > 0 and fy > 0 and np.isfinite([fx, fy, cx, cy]).all()):
            raise ValueError(f"camera: expected finite intrinsics with fx, fy > 0, got {camera}")
        models = normalize_models_config(_group(cfg, "models"))
        scene = _dataclass_from(SceneSamplerConfig, _group(cfg, "scene"), "scene")
        randomization = _dataclass_from(
            RandomizationConfig, _group(cfg, "randomization"), "randomization"
        )
        if randomization.background_dir:
            # Checked here, in the calling process: a worker that fails to start would be
            # restarted by the pool forever.
            try:
                folder = BackgroundImages(randomization.background_dir).folder
            except ValueError as err:
                raise ValueError(f"randomization.{err}") from None
            randomization.background_dir = str(folder.resolve())
        sensor_cfg = _group(cfg, "depth_sensor")
        enabled = bool(sensor_cfg.get("enabled", False))
        sensor = _dataclass_from(DepthSensorModel, sensor_cfg, "depth_sensor", exclude=("enabled",))
        splits = {k: float(v) for k, v in _group(cfg, "splits").items()} or {
            "train": 0.8,
            "val": 0.1,
            "test": 0.1,
        }
        if set(splits) - set(SPLIT_NAMES):
            raise ValueError(
                f"splits: unknown keys {sorted(set(splits) - set(SPLIT_NAMES))}; "
                f"valid keys are {list(SPLIT_NAMES)}"
            )
        splits = {name: splits.get(name, 0.0) for name in SPLIT_NAMES}
        if any(v < 0 for v in splits.values()) or abs(sum(splits.values()) - 1.0) > 1e-6:
            raise ValueError(f"splits: expected fractions >= 0 summing to 1, got {splits}")
        labels = _group(cfg, "labels")
        unknown = sorted(set(labels) - {"handle_min_pixels", "handle_min_fraction"})
        if unknown:
            raise ValueError(
                f"labels: unknown keys {unknown}; "
                "valid keys are ['handle_min_fraction', 'handle_min_pixels']"
            )
        render = _group(cfg, "render")
        unknown = sorted(set(render) - {"antialiasing"})
        if unknown:
            raise ValueError(f"render: unknown keys {unknown}; valid keys are ['antialiasing']")
        antialiasing = str(render.get("antialiasing", "edges"))
        if antialiasing not in ANTIALIASING:
            raise ValueError(
                f"render.antialiasing: expected one of {list(ANTIALIASING)}, got {antialiasing!r}"
            )
        storage = _group(cfg, "storage")
        unknown = sorted(set(storage) - {"png_compression", "depth_compression"})
        if unknown:
            raise ValueError(
                f"storage: unknown keys {unknown}; "
                "valid keys are ['depth_compression', 'png_compression']"
            )
        png_compression = int(storage.get("png_compression", 0))
        if not 0 <= png_compression <= 9:
            raise ValueError(f"storage.png_compression: expected 0..9, got {png_compression}")
        return cls(
            name=str(cfg.get("name", "dataset")),
            image_size=(int(size[0]), int(size[1])),
            K=np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]),
            models=models,
            scene=scene,
            randomization=randomization,
            depth_sensor=sensor if enabled else None,
            splits=splits,
            handle_min_pixels=int(labels.get("handle_min_pixels", 20)),
            handle_min_fraction=float(labels.get("handle_min_fraction", 0.005)),
            antialiasing=antialiasing,
            png_compression=png_compression,
            depth_compression=bool(storage.get("depth_compression", False)),
        )

    def to_dict(self) -> dict[str, Any]:
        """The normalised, JSON-ready mapping (every default spelled out)."""
        sensor = {"enabled": self.depth_sensor is not None}
        sensor.update(dataclasses.asdict(self.depth_sensor or DepthSensorModel()))
        return to_plain(
            {
                "name": self.name,
                "image_size": list(self.image_size),
                "camera": {
                    "fx": self.K[0, 0],
                    "fy": self.K[1, 1],
                    "cx": self.K[0, 2],
                    "cy": self.K[1, 2],
                },
                "models": self.models,
                "scene": dataclasses.asdict(self.scene),
                "randomization": dataclasses.asdict(self.randomization),
                "depth_sensor": sensor,
                "splits": self.splits,
                "labels": {
                    "handle_min_pixels": self.handle_min_pixels,
                    "handle_min_fraction": self.handle_min_fraction,
                },
                "render": {"antialiasing": self.antialiasing},
                "storage": {
                    "png_compression": self.png_compression,
                    "depth_compression": self.depth_compression,
                },
            }
        )
