"""One synthetic image and its labels: sample a scene, enforce visibility, render, label.

The visibility rule of the sampler config is enforced here, where a label render exists: every
labelled object must show at least ``min_visible_fraction`` of its amodal mask and at least
``min_visible_pixels`` pixels. Objects that fail are removed (removing an object only uncovers
the others, so the survivors still pass) and the label pass is drawn again; when fewer than
``num_objects[0]`` objects remain, the whole scene is sampled again, up to ``max_attempts``
times, after which the fullest scene found is kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from posenet.assets.model import ObjectModel
from posenet.data.dataset_config import DatasetConfig
from posenet.data.labels import SceneLabels, compute_labels
from posenet.render.randomization import BackgroundImages
from posenet.render.renderer import LabelRender, SceneRenderer, shared_renderer
from posenet.render.sampler import sample_scene
from posenet.render.scene import SceneDescription

__all__ = ["SyntheticSample", "synthesize_sample", "visibility_failures"]


@dataclass
class SyntheticSample:
    """A rendered image with its labels and the scene that produced them."""

    rgb: np.ndarray
    labels: SceneLabels
    scene: SceneDescription


def visibility_failures(
    scene: SceneDescription, render: LabelRender, min_fraction: float, min_pixels: int
) -> list[int]:
    """Instance ids of labelled objects below the visible fraction or pixel count."""
    failing = []
    for k, obj in enumerate(scene.labelled):
        visible = int(np.count_nonzero(render.instance_map == obj.instance_id))
        amodal = int(np.count_nonzero(render.amodal[k]))
        if visible < min_pixels or visible < min_fraction * amodal:
            failing.append(obj.instance_id)
    return failing


def synthesize_sample(
    models: Sequence[ObjectModel],
    config: DatasetConfig,
    rng: np.random.Generator,
    renderer: SceneRenderer | None = None,
    backgrounds: BackgroundImages | None = None,
) -> SyntheticSample:
    """Render one labelled image of objects drawn from ``models``.

    Args:
        models: the labelled-object pool of this image's split.
        config: the dataset configuration.
        rng: the image's random generator (all randomness comes from it).
        renderer: defaults to the process's shared renderer.
        backgrounds: user background images, or None for procedural backgrounds.

    Returns:
        RGB, labels and scene.

    Raises:
        RuntimeError: when no attempt placed a single visible object (for example objects too
            small for the image size, or a camera too far away).
    """
    renderer = renderer or shared_renderer()
    sampler = config.scene
    best: tuple[SceneDescription, LabelRender] | None = None
    for _ in range(sampler.max_attempts):
        scene = sample_scene(
            models, sampler, config.randomization, config.K, config.image_size, rng, backgrounds
        )
        render = renderer.render_labels(scene)
        failing = visibility_failures(
            scene, render, sampler.min_visible_fraction, sampler.min_visible_pixels
        )
        if failing:
            scene = scene.without(failing)
            render = renderer.render_labels(scene)
        if best is None or len(scene.labelled) > len(best[0].labelled):
            best = (scene, render)
        if len(scene.labelled) >= sampler.num_objects[0]:
            break
    scene, render = best
    if not scene.labelled:
        raise RuntimeError(
            f"no visible object in {sampler.max_attempts} attempts: objects may be too small for "
            f"image size {config.image_size} (min_visible_pixels={sampler.min_visible_pixels}) "
            "or out of view"
        )
    labels = compute_labels(scene, render, config.handle_min_pixels, config.handle_min_fraction)
    if config.depth_sensor is not None:
        labels.depth = config.depth_sensor.apply(labels.depth_clean, rng)
    rgb = renderer.render_rgb(scene, config.antialiasing, render)
    return SyntheticSample(rgb=rgb, labels=labels, scene=scene)
