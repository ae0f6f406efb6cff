"""posenet.render: pyrender scenes (EGL), scene sampling and domain randomisation.

Importing this package sets ``PYOPENGL_PLATFORM=egl`` unless the user set it, before pyrender or
PyOpenGL is imported, so rendering works headless on Mesa (CPU) and NVIDIA (GPU) drivers. (If
pyrender was imported earlier in the process, set the variable before that import.)
"""

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from posenet.render.depth_sensor import DepthSensorModel  # noqa: E402
from posenet.render.randomization import BackgroundImages, RandomizationConfig  # noqa: E402
from posenet.render.renderer import LabelRender, SceneRenderer, shared_renderer  # noqa: E402
from posenet.render.sampler import SceneSamplerConfig, sample_scene  # noqa: E402
from posenet.render.scene import (  # noqa: E402
    Light,
    PlacedObject,
    SceneDescription,
    SurfaceMaterial,
    TablePlane,
)

__all__ = [
    "BackgroundImages",
    "DepthSensorModel",
    "LabelRender",
    "Light",
    "PlacedObject",
    "RandomizationConfig",
    "SceneDescription",
    "SceneRenderer",
    "SceneSamplerConfig",
    "SurfaceMaterial",
    "TablePlane",
    "sample_scene",
    "shared_renderer",
]
