"""The same scene gives the same PNG bytes in any process (issue 18, item 6).

pyrender iterates its light nodes as a Python set ordered by memory address, so the lit pass
summed the lights in a different order from one process to the next and a few pixels differed
by one grey level. posenet's renderer binds them in the scene description's order.

Run as a script (``python tests/render/test_deterministic_render.py <padding>``) it renders
:func:`many_light_scenes` three times, each after more allocations (``padding`` of them first),
and prints the digests of the PNG bytes, one a line.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import trimesh

from posenet.assets.model import ObjectModel
from posenet.render.renderer import shared_renderer
from posenet.render.scene import Light, PlacedObject, SceneDescription

REPO_ROOT = Path(__file__).resolve().parents[2]


def many_light_scenes(count: int = 4, size: tuple[int, int] = (120, 160)) -> list:
    """Scenes of a sphere under nine lights, three of each kind: with three or more lights of
    one kind the shader's sum over them depends on their order (floating-point addition is not
    associative)."""
    H, W = size
    K = np.array([[200.0, 0.0, W / 2 - 0.5], [0.0, 200.0, H / 2 - 0.5], [0.0, 0.0, 1.0]])
    sphere = ObjectModel("sphere", 1, trimesh.creation.icosphere(subdivisions=4, radius=0.1))
    scenes = []
    for seed in range(count):
        rng = np.random.default_rng(seed)
        lights = [
            Light(
                kind,
                color=tuple(rng.uniform(0.5, 1.0, 3)),
                intensity=float(rng.uniform(0.05, 0.4)),
                position=rng.uniform(-0.4, 0.4, 3) * [1.0, 1.0, 0.5],
                direction=np.array([*rng.uniform(-0.5, 0.5, 2), 1.0]),
            )
            for kind in ["point"] * 3 + ["directional"] * 3 + ["spot"] * 3
        ]
        placed = PlacedObject(sphere, np.eye(3), np.array([0.0, 0.0, 0.6]), 1)
        scenes.append(SceneDescription(K=K, image_size=size, objects=[placed], lights=lights))
    return scenes


def png_digest(scenes) -> str:
    """SHA-256 of the PNG encodings of the scenes' RGB renders, in order."""
    digest = hashlib.sha256()
    for scene in scenes:
        ok, png = cv2.imencode(".png", shared_renderer().render_rgb(scene))
        assert ok
        digest.update(png.tobytes())
    return digest.hexdigest()


def test_lights_are_bound_in_the_order_of_the_scene_description():
    scene = many_light_scenes(count=1)[0]
    renderer = shared_renderer()
    renderer.render_rgb(scene)
    bound = [node.light.intensity for node in renderer._built.scene.light_nodes]
    assert bound == [light.intensity for light in scene.lights]


def test_the_previous_images_lights_are_gone_and_every_mesh_is_listed():
    box = ObjectModel("box", 1, trimesh.creation.box((0.1, 0.1, 0.1)))
    K = np.array([[100.0, 0.0, 31.5], [0.0, 100.0, 23.5], [0.0, 0.0, 1.0]])
    renderer = shared_renderer()
    for intensities in ([1.0, 2.0, 3.0], [0.5, 0.25]):
        scene = SceneDescription(
            K=K,
            image_size=(48, 64),
            objects=[PlacedObject(box, np.eye(3), np.array([0.0, 0.0, 0.5]), 1)],
            lights=[Light("point", intensity=i, position=np.zeros(3)) for i in intensities],
        )
        renderer.render_rgb(scene)
        pr_scene = renderer._built.scene
        assert [n.light.intensity for n in pr_scene.light_nodes] == intensities
        # pyrender's own set of mesh nodes: the ordered list holds the same nodes.
        mesh_nodes = pr_scene.mesh_nodes
        assert len(mesh_nodes) == len(pr_scene._mesh_nodes)
        assert set(mesh_nodes) == pr_scene._mesh_nodes


def test_same_scene_same_png_bytes_in_processes_with_other_hash_seeds_and_memory():
    digests = []
    # Before the fix the twelve renders gave two different digests, in each of three runs.
    for hash_seed, padding in [(0, 0), (1, 1237), (2, 2474), (3, 4711)]:
        env = {**os.environ, "PYTHONHASHSEED": str(hash_seed), "PYOPENGL_PLATFORM": "egl"}
        done = subprocess.run(
            [sys.executable, __file__, str(padding)],
            cwd=REPO_ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        digests += done.stdout.strip().splitlines()[-3:]
    assert len(digests) == 12 and len(set(digests)) == 1, digests
    # This process, whose renderer drew other scenes before, writes the same bytes.
    assert png_digest(many_light_scenes()) == digests[0]


if __name__ == "__main__":
    # Live objects of varying number and size move every later allocation, the lights' included.
    padding = [bytearray(k % 97 + 1) for k in range(int(sys.argv[1]))]
    for extra in (0, 333, 777):
        padding += [bytearray(k % 89 + 1) for k in range(extra)]
        print(png_digest(many_light_scenes()))
