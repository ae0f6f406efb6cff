"""What the training tests share: composing configs/train.yaml in-process, the smoke-run
dataset settings, and scene items built from arrays (no rendering).

A plain module beside tests/conftest.py (which is on sys.path for every test), imported by name:
``from training_setup import compose_train_config``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig

REPO_ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO_ROOT / "configs"


def compose_train_config(
    overrides: Sequence[str], output_dir: Path, data_dir: Path | None = None
) -> DictConfig:
    """configs/train.yaml composed with ``overrides``, writing into ``output_dir``.

    Progress bars are off and runs log to CSV only, to keep test output short.
    """
    from hydra import compose, initialize_config_dir

    fixed = [f"paths.root_dir={REPO_ROOT}", f"paths.output_dir={output_dir}"]
    if data_dir is not None:
        fixed.append(f"paths.data_dir={data_dir}")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("train", overrides=[*overrides, *fixed, "~callbacks.progress_bar"])


TINY_DATASETS = {"nocs": "nocs", "instance": "coords"}  # dataset -> an experiment that uses it


def smoke_generate_config(experiment: str) -> DictConfig:
    """The ``generate`` entry of ``experiment=<experiment> debug=smoke``: what a smoke run would
    generate (64x48 renders, 8 scenes)."""
    cfg = compose_train_config([f"experiment={experiment}", "debug=smoke"], Path("/unused"))
    return cfg.data.sources.synthetic.generate


class FakeScenes:
    """Scene items with the SceneDataset contract, built from arrays (no rendering).

    Each scene holds two objects: rectangles of pixels on a tilted plane, with exact labels
    (coords = R^T (x - t) of the back-projected depth, NOCS from the model's box), random
    colours, a shared 0.1 x 0.08 x 0.06 m box model per obj_id and random poses.
    """

    def __init__(
        self, num_scenes: int = 3, size: tuple[int, int] = (120, 160), seed: int = 0
    ) -> None:
        import numpy as np
        import trimesh
        from scipy.spatial.transform import Rotation

        from posenet.assets.model import ObjectModel
        from posenet.geometry.camera import depth_to_point_map
        from posenet.geometry.symmetry import Symmetry

        H, W = size
        self.K = np.array([[150.0, 0.0, (W - 1) / 2], [0.0, 150.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
        self.models = {
            1: ObjectModel("box_a", 1, trimesh.creation.box((0.1, 0.08, 0.06)), category="laptop"),
            2: ObjectModel(
                "can_b",
                2,
                trimesh.creation.cylinder(0.03, 0.1, sections=32),
                category="can",
                symmetry=Symmetry.about_axis((0.0, 0.0, 1.0)),
            ),
        }
        rng = np.random.default_rng(seed)
        self.items = []
        for scene in range(num_scenes):
            v, u = np.mgrid[0:H, 0:W]
            depth = (0.6 + 0.001 * u + 0.0005 * v).astype(np.float32)
            points = depth_to_point_map(depth, self.K)
            mask = np.zeros((H, W), dtype=np.uint8)
            coords = np.zeros((H, W, 3), dtype=np.float32)
            rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            objects = []
            for instance, (obj_id, (x, y, w, h)) in enumerate(
                [(1, (20, 15, 40, 30)), (2, (90, 50, 30, 45))], 1
            ):
                x, y = x + int(rng.integers(0, 10)), y + int(rng.integers(0, 10))
                mask[y : y + h, x : x + w] = instance
                R = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
                t = points[y + h // 2, x + w // 2].astype(np.float64)
                coords[y : y + h, x : x + w] = (points[y : y + h, x : x + w] - t) @ R
                model = self.models[obj_id]
                objects.append(
                    {
                        "instance_id": instance,
                        "category": model.category,
                        "obj_id": obj_id,
                        "name": model.name,
                        "R": R,
                        "t": t,
                        "scale": model.diagonal,
                        "size": model.extents,
                        "center": model.center,
                        "symmetry": model.symmetry,
                        "handle_visible": None,
                        "visib_fract": 0.9,
                        "bbox_visib": [x, y, w, h],
                        "bbox_obj": [x, y, w, h],
                    }
                )
            nocs = np.zeros_like(coords)
            self.items.append(
                {
                    "rgb": rgb,
                    "depth": depth,
                    "mask": mask,
                    "coords": coords,
                    "nocs": nocs,
                    "K": self.K,
                    "objects": objects,
                    "scene_id": scene,
                }
            )

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict:
        return self.items[index]


def overfit_losses(model, batch: dict, steps: int = 60, lr: float = 3e-3) -> list[float]:
    """Losses of ``steps`` Adam steps of ``model._loss`` on one fixed batch."""
    import torch

    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    losses = []
    for _ in range(steps):
        total = model._loss(batch)[0]
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        losses.append(total.item())
    return losses
