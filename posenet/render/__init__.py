"""posenet.render: pyrender scenes (EGL), scene sampling and domain randomisation.

Importing this package sets ``PYOPENGL_PLATFORM=egl`` unless the user set it, before pyrender or
PyOpenGL is imported, so rendering works headless on Mesa (CPU) and NVIDIA (GPU) drivers. (If
pyrender was imported earlier in the process, set the variable before that import.)

The names below are imported on first use: reading a dataset (which uses the scene and label
types) never loads pyrender or an OpenGL library.
"""

import os
from importlib import import_module

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

_HOMES = {
    "BackgroundImages": "posenet.render.randomization",
    "DepthSensorModel": "posenet.render.depth_sensor",
    "LabelRender": "posenet.render.renderer",
    "Light": "posenet.render.scene",
    "PlacedObject": "posenet.render.scene",
    "RandomizationConfig": "posenet.render.randomization",
    "SceneDescription": "posenet.render.scene",
    "SceneRenderer": "posenet.render.renderer",
    "SceneSamplerConfig": "posenet.render.sampler",
    "SurfaceMaterial": "posenet.render.scene",
    "TablePlane": "posenet.render.scene",
    "sample_scene": "posenet.render.sampler",
    "shared_renderer": "posenet.render.renderer",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'posenet.render' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
