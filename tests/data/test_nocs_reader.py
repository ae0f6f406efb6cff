"""NOCS CAMERA and REAL275 read as scene items: files written here as the authors' formats specify
them (hughw19/NOCS_CVPR2019 dataset.py, SPD's preprocess/pose_data.py), checked against
hand-known values; native -> export_nocs -> SceneDataset round trips in both layouts; the pose
alignment on posenet's renders; errors that name the file; a NOCS root as a training source."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

# roma (through the RANSAC) must be imported before a fixture renders with EGL in this process:
# importing torch._dynamo (roma imports it) after an EGL context exists segfaults here.
import posenet.geometry.ransac  # noqa: F401
from posenet.assets.categories import CATEGORIES, CATEGORY_IDS
from posenet.data import SceneDataset, export_nocs
from posenet.data.dataset import default_split
from posenet.data.nocs_format import CAMERA_K, REAL_K, SYNSETS
from posenet.data.nocs_reader import NocsScenes, find_nocs_layout
from posenet.geometry.rotations import geodesic_distance
from posenet.geometry.symmetry import Symmetry

H, W = 6, 8


def _rotation(angle: float, axis: tuple[float, float, float]) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return cv2.Rodrigues(axis * angle)[0]


def _cube_obj(path: Path, half: tuple[float, float, float]) -> None:
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    faces = [
        (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
        (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),
    ]  # fmt: skip
    lines = [f"v {x} {y} {z}" for x, y, z in corners] + [
        f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def _write_image(
    stem: Path,
    mask: np.ndarray,
    coord_rgb: np.ndarray,
    depth: np.ndarray,
    meta: str,
    label: dict | None = None,
    protocol: int = 2,
) -> None:
    """One image in the authors' files: BGR colour and coord, mask with 255 background."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    color = np.arange(H * W * 3, dtype=np.uint8).reshape(H, W, 3)
    assert cv2.imwrite(f"{stem}_color.png", color)
    assert cv2.imwrite(f"{stem}_mask.png", mask.astype(np.uint8))
    assert cv2.imwrite(f"{stem}_coord.png", coord_rgb[..., ::-1].copy())
    assert cv2.imwrite(f"{stem}_depth.png", depth)
    Path(f"{stem}_meta.txt").write_text(meta)
    if label is not None:
        Path(f"{stem}_label.pkl").write_bytes(pickle.dumps(label, protocol=protocol))


# Two instances on a 6x8 image: a bottle (1) and a mug (2); a distractor of class 0 (3) and an
# id without a meta line (5) must read as background; instance 4 has a meta line but no pixels.
MASK = np.full((H, W), 255, dtype=np.uint8)
MASK[1:3, 1:4] = 1
MASK[3:5, 4:7] = 2
MASK[0, 7] = 3
MASK[5, 0] = 5
COORD = np.zeros((H, W, 3), dtype=np.uint8)
COORD[1:3, 1:4] = (51, 102, 204)  # NOCS (0.2, 0.4, 1 - 0.8)
COORD[3:5, 4:7] = (255, 0, 102)  # NOCS (1, 0, 0.6)
BOTTLE_POSE = (0.25, _rotation(0.3, (1, 2, 3)), np.array([0.01, -0.02, 0.6]))
MUG_LABEL = (0.3, _rotation(-1.1, (0, 1, 0)), np.array([-0.05, 0.04, 0.7]))
MUG_SHIFT, MUG_S0 = np.array([0.12, 0.0, -0.01]), 0.8
MUG_MODEL = "f42a9784d165ad2f5e723252788c3d6e"
BOTTLE_MODEL = "1a7ba1f4c892e2da30711cdbdbc73924"


def _label(poses, instance_ids, class_ids, models, handles=None) -> dict:
    """A label dict with SPD's keys and types (lists of ints and names, float32 arrays)."""
    label = {
        "class_ids": list(class_ids),
        "bboxes": np.zeros((len(poses), 4), dtype=np.int32),
        "scales": np.array([p[0] for p in poses], dtype=np.float32),
        "rotations": np.array([p[1] for p in poses], dtype=np.float32),
        "translations": np.array([p[2] for p in poses], dtype=np.float32),
        "instance_ids": list(instance_ids),
        "model_list": list(models),
    }
    if handles is not None:
        label["handle_visibility"] = np.array(handles)
    return label


@pytest.fixture
def camera_root(tmp_path):
    """A CAMERA root with one labelled image (meta without a final newline) and its models."""
    data = tmp_path / "data"
    depth = np.zeros((H, W, 3), dtype=np.uint8)
    depth[..., 0] = 9  # the blue channel carries nothing
    depth[1:3, 1:4, 1:] = (2, 88)  # 2 * 256 + 88 = 600 mm
    depth[3:5, 4:7, 1:] = (2, 188)  # 700 mm
    depth[1, 1, 1:] = (125, 1)  # 32001: CAMERA's "no depth"
    meta = (
        f"1 1 {SYNSETS['bottle']} {BOTTLE_MODEL}\n2 6 {SYNSETS['mug']} {MUG_MODEL}\n"
        f"3 0 00000000 distractor0\n4 2 {SYNSETS['bowl']} bowl0"
    )
    label = _label([BOTTLE_POSE, MUG_LABEL], [1, 2], [1, 6], [BOTTLE_MODEL, MUG_MODEL], [1, 0])
    _write_image(data / "camera" / "train" / "00000" / "0000", MASK, COORD, depth, meta, label)
    models = data / "obj_models" / "train"
    for synset, name, box in (
        (SYNSETS["bottle"], BOTTLE_MODEL, [[0.1, 0.3, 0.1], [-0.1, -0.3, -0.1]]),
        (SYNSETS["mug"], MUG_MODEL, [[0.2, 0.15, 0.1], [-0.2, -0.15, -0.1]]),
        (SYNSETS["bowl"], "bowl0", [[0.3, 0.1, 0.3], [-0.3, -0.1, -0.3]]),
    ):
        _cube_obj(models / synset / name / "model.obj", tuple(box[0]))
        np.savetxt(models / synset / name / "bbox.txt", np.array(box))
    (data / "obj_models" / "mug_meta.pkl").write_bytes(
        pickle.dumps({MUG_MODEL: [MUG_SHIFT, np.float64(MUG_S0)]}, protocol=2)
    )
    return data / "camera"


def test_camera_files_read_as_the_authors_loader_reads_them(camera_root):
    dataset = SceneDataset(camera_root)
    assert dataset.layout == "nocs" and len(dataset) == 1
    item = dataset[0]
    assert item["split"] == "train" and item["scene_id"] == 0 and item["im_id"] == 0
    np.testing.assert_array_equal(item["K"], CAMERA_K)
    assert np.array_equal(
        item["rgb"][..., ::-1], cv2.imread(str(camera_root / "train/00000/0000_color.png"))
    )
    # Depth: 256 * G + R of the BGR file, in metres; 32001 is no depth.
    assert item["depth"].dtype == np.float32
    assert item["depth"][2, 2] == pytest.approx(0.6) and item["depth"][3, 4] == pytest.approx(0.7)
    assert item["depth"][1, 1] == 0 and item["depth"][0, 0] == 0
    # Mask: the bottle and the mug; the class-0 object and the id without meta are background.
    expected = np.where(MASK == 1, 1, np.where(MASK == 2, 2, 0))
    np.testing.assert_array_equal(item["mask"], expected)
    assert item["mask"].dtype == np.int64
    # NOCS: RGB / 255 with z = 1 - B / 255, zero off the instances.
    np.testing.assert_allclose(item["nocs"][1, 1], [0.2, 0.4, 0.2], atol=1e-6)
    np.testing.assert_allclose(item["nocs"][3, 4], [1.0, 0.0, 0.6], atol=1e-6)
    assert np.all(item["nocs"][expected == 0] == 0)
    bottle, mug = item["objects"]
    assert [bottle["instance_id"], mug["instance_id"]] == [1, 2]
    assert (bottle["category"], mug["category"]) == ("bottle", "mug")
    assert (bottle["name"], mug["name"]) == (BOTTLE_MODEL, MUG_MODEL)
    # The bottle's label as it is: x = s R (nocs - 0.5) + T, the object frame the NOCS box.
    s, R, T = BOTTLE_POSE
    assert bottle["scale"] == pytest.approx(s, rel=1e-6)
    np.testing.assert_allclose(bottle["R"], R, atol=1e-6)
    np.testing.assert_allclose(bottle["t"], T, atol=1e-6)
    np.testing.assert_array_equal(bottle["center"], np.zeros(3))
    extents = np.array([0.2, 0.6, 0.2])
    np.testing.assert_allclose(bottle["size"], s * extents / np.linalg.norm(extents), rtol=1e-6)
    np.testing.assert_allclose(item["coords"][1, 2], s * (item["nocs"][1, 2] - 0.5), rtol=1e-6)
    assert bottle["symmetry"] == Symmetry.about_axis((0.0, 1.0, 0.0))
    assert bottle["handle_visible"] is None and bottle["bbox_visib"] == [1, 1, 3, 2]
    # The mug's label is SPD's re-centred pose: s = s' s0 and T = T' + s R shift.
    s_label, R, T_label = MUG_LABEL
    assert mug["scale"] == pytest.approx(s_label * MUG_S0, rel=1e-6)
    np.testing.assert_allclose(mug["t"], T_label + s_label * MUG_S0 * R @ MUG_SHIFT, atol=1e-6)
    assert mug["handle_visible"] is False and mug["symmetry"].kind == "none"
    assert item["amodal"].shape == (2, H, W) and np.array_equal(item["amodal"][1], MASK == 2)
    # obj_ids number the category models of every subset in name order.
    assert dataset.models[bottle["obj_id"]].name == BOTTLE_MODEL
    assert sorted(dataset.models) == [1, 2, 3]
    mesh = dataset.models[mug["obj_id"]]
    assert mesh.diagonal == pytest.approx(1.0) and mesh.category == "mug"
    np.testing.assert_allclose(mesh.center, 0.0, atol=1e-12)


def test_real_files_uint16_depth_and_real_folder_names(tmp_path):
    """REAL's split folders as ``real/{train,test}``: uint16 depth, three-word meta lines ending in
    newlines, extents in metres; an instance with too few depth points for an alignment stays in
    the mask and out of ``objects``."""
    data = tmp_path / "data"
    depth = np.zeros((H, W), dtype=np.uint16)
    depth[1:3, 1:4] = 612
    name = "bottle_red_stanford_norm"
    meta = f"1 1 {name}\n2 6 mug_daniel_norm\n"
    label = _label([BOTTLE_POSE], [1], [1], [name])
    _write_image(data / "real" / "test" / "scene_3" / "0007", MASK, COORD, depth, meta, label, 4)
    for model, extents in ((name, "0.087 0.211 0.087\n"), ("mug_daniel_norm", "0.1 0.09 0.08\n")):
        _cube_obj(data / "obj_models" / "real_test" / f"{model}.obj", (0.04, 0.1, 0.04))
        (data / "obj_models" / "real_test" / f"{model}.txt").write_text(extents)
    for root in (data / "real", data / "real" / "test", data / "real" / "test" / "scene_3"):
        dataset = SceneDataset(root)
        assert dataset.layout == "nocs" and dataset._reader.kind == "real"
        item = dataset[0]
        assert (item["split"], item["scene_id"], item["im_id"]) == ("test", 3, 7)
        np.testing.assert_array_equal(item["K"], REAL_K)
        assert item["depth"][1, 1] == pytest.approx(0.612)
        (bottle,) = item["objects"]  # the mug has no depth: not aligned, not an object
        assert set(np.unique(item["mask"])) == {0, 1, 2}
        s, R, T = BOTTLE_POSE
        extents = np.array([0.087, 0.211, 0.087])
        np.testing.assert_allclose(bottle["size"], s * extents / np.linalg.norm(extents), rtol=1e-6)
        np.testing.assert_allclose(bottle["R"], R, atol=1e-6)
        np.testing.assert_allclose(item["coords"][3, 4], 0.0)
        assert dataset.models[bottle["obj_id"]].extents == pytest.approx([0.08, 0.2, 0.08])
    with pytest.raises(ValueError, match="splits \\['test'\\], not 'train'"):
        SceneDataset(data / "real", split="train")


def test_layout_detection_and_split_names(tmp_path):
    depth = np.zeros((H, W), dtype=np.uint16)
    for folder in (
        "real_train/scene_1",
        "real_train/scene_10",
        "real_train/scene_2",
        "real_test/scene_1",
    ):
        for image in ("0001", "0000"):
            _write_image(tmp_path / "real" / folder / image, MASK, COORD, depth, "")
    layout = find_nocs_layout(tmp_path / "real")
    assert layout.kind == "real" and layout.split_names == ["test", "train"]
    scenes = NocsScenes(tmp_path / "real", split="train")
    # Folders and images in numeric order.
    assert [(f.name, s) for _, f, s in scenes.items] == [
        (f, i) for f in ("scene_1", "scene_2", "scene_10") for i in ("0000", "0001")
    ]
    assert default_split(tmp_path / "real", "val") is None
    assert default_split(tmp_path / "real", "test") == "test"
    _write_image(tmp_path / "camera" / "val" / "00000" / "0000", MASK, COORD, depth, "")
    assert default_split(tmp_path / "camera", "test") == "val"
    assert find_nocs_layout(tmp_path / "camera" / "val").kind == "camera"
    assert find_nocs_layout(tmp_path / "camera" / "val" / "00000").split_names == ["val"]
    shutil.copytree(tmp_path / "camera" / "val", tmp_path / "real" / "val")
    with pytest.raises(ValueError, match="both CAMERA .* and REAL"):
        SceneDataset(tmp_path / "real")
    (tmp_path / "other").mkdir()
    assert find_nocs_layout(tmp_path / "other") is None
    with pytest.raises(ValueError, match="neither .* a NOCS dataset"):
        SceneDataset(tmp_path / "other")


def test_errors_name_the_file(camera_root, tmp_path):
    folder = camera_root / "train" / "00000"
    label = (folder / "0000_label.pkl").read_bytes()
    (folder / "0000_meta.txt").write_text("1 1 a\n2 x y z\n")
    with pytest.raises(ValueError, match=r"0000_meta\.txt: line 2"):
        SceneDataset(camera_root)[0]
    (folder / "0000_meta.txt").write_text(f"1 7 {SYNSETS['bottle']} {BOTTLE_MODEL}\n")
    with pytest.raises(ValueError, match=r"0000_meta\.txt: line 1: class id 7"):
        SceneDataset(camera_root)[0]
    (folder / "0000_meta.txt").write_text(f"1 1 {SYNSETS['bottle']} {BOTTLE_MODEL}\n")
    (folder / "0000_label.pkl").write_bytes(b"cos\nsystem\n(S'true'\ntR.")
    with pytest.raises(ValueError, match=r"0000_label\.pkl.*os\.system"):
        SceneDataset(camera_root)[0]
    (folder / "0000_label.pkl").write_bytes(pickle.dumps({"instance_ids": [1]}))
    with pytest.raises(ValueError, match=r"0000_label\.pkl: missing key 'scales'"):
        SceneDataset(camera_root)[0]
    (folder / "0000_label.pkl").write_bytes(label)
    bbox = camera_root.parent / "obj_models/train" / SYNSETS["bottle"] / BOTTLE_MODEL / "bbox.txt"
    bbox.write_text("0.1 0.2 0.3\n")
    with pytest.raises(ValueError, match=r"bbox\.txt: expected 2 rows"):
        SceneDataset(camera_root)[0]
    assert cv2.imwrite(str(folder / "0000_depth.png"), np.zeros((H, W), np.uint8))
    with pytest.raises(ValueError, match=r"0000_depth\.png: depth: expected a uint16"):
        SceneDataset(camera_root)[0]
    (folder / "0000_color.png").write_bytes(b"\x89PNG truncated")
    with pytest.raises(ValueError, match=r"0000_color\.png: not a readable image"):
        SceneDataset(camera_root)[0]
    shutil.rmtree(camera_root.parent / "obj_models")
    shutil.copy(folder / "0000_coord.png", folder / "0000_color.png")
    assert cv2.imwrite(str(folder / "0000_depth.png"), np.zeros((H, W), np.uint16))
    with pytest.raises(ValueError, match="no obj_models/ folder"):
        SceneDataset(camera_root)[0]
    assert cv2.imwrite(str(folder / "0000_mask.png"), np.zeros((H + 1, W), np.uint8))
    with pytest.raises(ValueError, match=r"0000_mask\.png: a 7x8 image"):
        SceneDataset(camera_root)[0]


# ------------------------------------------------------------------ native -> NOCS -> reader
@pytest.fixture(scope="module", params=["real", "camera"])
def exported(request, tiny_dataset, tmp_path_factory):
    return request.param, export_nocs(
        tiny_dataset, tmp_path_factory.mktemp("nocs") / request.param, layout=request.param
    )


def test_export_round_trip_matches_the_native_items(exported, tiny_dataset):
    layout, root = exported
    nocs = SceneDataset(root)
    assert nocs.layout == "nocs" and nocs._reader.kind == layout
    for split in ("train", "val", "test"):
        native, read = SceneDataset(tiny_dataset, split), SceneDataset(root, split)
        assert len(read) == len(native) > 0
        for index in range(len(native)):
            a, b = native[index], read[index]
            assert b["split"] == split
            assert np.array_equal(a["rgb"], b["rgb"])
            np.testing.assert_allclose(b["K"], a["K"])
            assert np.abs(b["depth"] - a["depth"]).max() <= 0.0005 + 1e-6
            np.testing.assert_array_equal(b["mask"], a["mask"])
            fg = a["mask"] > 0
            assert np.abs(b["nocs"] - a["nocs"])[fg].max() <= 0.5 / 255 + 1e-6
            assert [o["instance_id"] for o in b["objects"]] == [
                o["instance_id"] for o in a["objects"]
            ]
            for o, p in zip(a["objects"], b["objects"]):
                assert (p["category"], p["name"]) == (o["category"], o["name"])
                assert p["scale"] == pytest.approx(o["scale"], rel=1e-6)
                np.testing.assert_allclose(p["size"], o["size"], rtol=1e-6)
                np.testing.assert_allclose(p["R"], o["R"], atol=1e-6)
                # The reader's frame is the NOCS box: t = R center + t_native.
                np.testing.assert_allclose(p["t"], o["R"] @ o["center"] + o["t"], atol=1e-6)
                assert p["symmetry"].kind == o["symmetry"].kind
                assert p["handle_visible"] == o["handle_visible"]
                pixels = b["mask"] == o["instance_id"]
                native_frame = a["coords"][pixels] - o["center"]
                assert np.abs(b["coords"][pixels] - native_frame).max() <= o["scale"] * 0.6 / 255
            model = nocs.models[b["objects"][0]["obj_id"]]
            size = b["objects"][0]["size"]
            if layout == "real":
                np.testing.assert_allclose(model.extents, size, rtol=1e-6)
            else:
                np.testing.assert_allclose(model.extents, size / np.linalg.norm(size), rtol=1e-6)


def test_export_is_walked_by_the_authors_loader(exported, tiny_dataset):
    """The files as hughw19/NOCS_CVPR2019 dataset.py and SPD's pose_data.py enumerate and parse
    them, reimplemented here from their description."""
    layout, root = exported
    info_splits = SceneDataset(tiny_dataset).info["splits"]["scenes"]
    for split in ("train", "val", "test"):
        image_dir = root / split
        folders = [p for p in image_dir.iterdir() if p.is_dir()]
        if layout == "camera":
            paths = [
                image_dir / f"{i // 10:05d}" / f"{i % 10:04d}" for i in range(10 * len(folders))
            ]
            paths = [p for p in paths if Path(f"{p}_color.png").exists()]
        else:
            paths = [
                Path(str(c)[: -len("_color.png")])
                for f in sorted(folders)
                for c in sorted(f.glob("*_color.png"))
            ]
        assert len(paths) == info_splits.count(split)
        for path in paths:
            mask = cv2.imread(f"{path}_mask.png")[:, :, 2]
            assert sorted(np.unique(mask))[-1] == 255
            depth = cv2.imread(f"{path}_depth.png", -1)
            if layout == "camera":
                assert depth.ndim == 3
                depth = np.uint16(depth[:, :, 1]) * 256 + np.uint16(depth[:, :, 2])
            assert depth.dtype == np.uint16
            lines = Path(f"{path}_meta.txt").read_text().splitlines(keepends=True)
            for line in lines:
                words = line[:-1].split(" ")  # the authors drop the last character
                assert len(words) == (4 if layout == "camera" else 3)
                if layout == "camera":
                    model = root / "obj_models" / split / words[2] / words[3]
                    assert (model / "model.obj").is_file()
                    bbox = np.loadtxt(model / "bbox.txt")
                    assert bbox.shape == (2, 3) and np.all(bbox[0] > bbox[1])
                else:
                    base = root / "obj_models" / f"real_{split}" / words[2]
                    assert Path(f"{base}.obj").is_file() and np.loadtxt(f"{base}.txt").shape == (3,)
            with open(f"{path}_label.pkl", "rb") as f:
                gts = pickle.load(f)
            for key in (
                "class_ids",
                "bboxes",
                "scales",
                "rotations",
                "translations",
                "instance_ids",
                "model_list",
            ):
                assert len(gts[key]) == len(gts["instance_ids"]) > 0
            for k, instance_id in enumerate(gts["instance_ids"]):
                y1, x1, y2, x2 = gts["bboxes"][k]
                rows, cols = np.nonzero(mask == instance_id)
                assert (y1, x1, y2, x2) == (rows.min(), cols.min(), rows.max() + 1, cols.max() + 1)
                assert CATEGORIES[int(gts["class_ids"][k])] in SYNSETS


def test_export_refuses_what_nocs_cannot_hold(tiny_dataset, camera_root, tmp_path):
    with pytest.raises(ValueError, match="layout: expected one of \\['camera', 'real'\\]"):
        export_nocs(tiny_dataset, tmp_path / "x", layout="bop")
    with pytest.raises(ValueError, match="not a native posenet dataset"):
        export_nocs(camera_root, tmp_path / "x")


# ------------------------------------------------------------------ alignment without labels
@pytest.fixture(scope="module", params=["clean", "sensor"])
def rendered(request, tmp_path_factory):
    """Eight 640x480 tabletop scenes at the NOCS camera (depth clean, or with the sensor model),
    and their REAL export without SPD labels, so that every pose comes from the alignment."""
    from posenet.data.generate import generate_dataset

    config = {
        "name": "alignment",
        "image_size": [480, 640],
        "camera": {"fx": 577.5, "fy": 577.5, "cx": 319.5, "cy": 239.5},
        "models": {"source": "procedural", "train_instances": 1, "test_instances": 1},
        "scene": {"num_objects": [3, 4], "num_distractors": [1, 1], "camera_distance": [0.5, 0.8]},
        "depth_sensor": {"enabled": request.param == "sensor"},
        "splits": {"train": 0.5, "val": 0.25, "test": 0.25},
    }
    base = tmp_path_factory.mktemp(f"render_{request.param}")
    native = generate_dataset(config, base / "native", 8, seed=1, workers=1, progress=False)
    return request.param, native, export_nocs(native, base / "real", labels=False)


def test_alignment_recovers_the_rendered_poses(rendered):
    name, native_root, root = rendered
    errors = []
    for split in SceneDataset(root)._reader.splits:
        native, read = SceneDataset(native_root, split), SceneDataset(root, split)
        for index in range(len(native)):
            a, b = native[index], read[index]
            got = {o["instance_id"]: o for o in b["objects"]}
            for o in a["objects"]:
                pixels = int(np.count_nonzero((a["mask"] == o["instance_id"]) & (a["depth"] > 0)))
                if pixels < 64:
                    assert o["instance_id"] not in got
                    continue
                p = got[o["instance_id"]]
                R, R_est = torch.from_numpy(o["R"]), torch.from_numpy(p["R"])
                if o["symmetry"].kind == "continuous":  # the y axis only, as NOCS scores them
                    cosine = float(np.dot(o["R"][:, 1], p["R"][:, 1]))
                    rotation = np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))
                else:
                    rotation = np.degrees(float(geodesic_distance(R, R_est)))
                translation = np.linalg.norm(o["R"] @ o["center"] + o["t"] - p["t"])
                errors.append((rotation, translation, abs(p["scale"] / o["scale"] - 1)))
    errors = np.array(errors)
    rotation, translation, scale = errors.T
    print(
        f"\nalignment on {len(errors)} rendered objects ({name} depth, 640x480, 0.5-0.8 m, "
        f"8-bit NOCS, mm depth): rotation mean {rotation.mean():.3f} max {rotation.max():.3f} "
        f"deg, translation mean {1000 * translation.mean():.3f} max "
        f"{1000 * translation.max():.3f} mm, scale mean {100 * scale.mean():.3f} max "
        f"{100 * scale.max():.3f} %"
    )
    assert len(errors) >= 10
    bounds = {"clean": (0.5, 2e-3, 5e-3), "sensor": (1.0, 3e-3, 1e-2)}[name]
    assert rotation.max() < bounds[0] and translation.max() < bounds[1] and scale.max() < bounds[2]


# ------------------------------------------------------------------ training source
def test_a_nocs_root_is_a_training_source(exported, tmp_path):
    from posenet.data.datamodule import PoseDataModule

    layout, root = exported
    copy = tmp_path / "nocs"
    shutil.copytree(root, copy)
    # The released datasets lack a split: REAL has no val, CAMERA no test.
    shutil.rmtree(copy / ("val" if layout == "real" else "test"))
    crop = {"crop_size": 32, "label_stride": 2, "min_box_size": 4.0, "model_points": 16}
    data = PoseDataModule(
        {"nocs": {"root": str(copy), "format": "nocs"}}, crop=crop, batch_size=4, eval_batch_size=4
    )
    data.setup("fit")
    data.setup("test")
    assert [d.scenes.split for d in data.datasets["train"]] == ["train"]
    if layout == "real":
        assert data.datasets["val"] == []
    else:
        assert [d.scenes.split for d in data.datasets["test"]] == ["val"]
    batch = next(iter(data.train_dataloader()))
    assert batch["rgb"].shape == (4, 3, 32, 32) and batch["coords"].shape == (4, 3, 16, 16)
    assert batch["model_points"].shape == (4, 16, 3)
    assert set(batch["class_index"].tolist()) <= set(range(len(CATEGORY_IDS)))
    # Labels stay consistent in the crop: coords / diagonal + 0.5 is the NOCS cube.
    nocs = batch["coords"] / batch["diagonal"][:, None, None, None] + 0.5
    fg = batch["mask"][:, None].expand_as(nocs)
    assert float(nocs[fg].min()) >= -1e-4 and float(nocs[fg].max()) <= 1 + 1e-4
    # A source's optional format entry refuses a root of another layout, and unknown names.
    with pytest.raises(ValueError, match="sources.nocs.format: expected a bop dataset at"):
        PoseDataModule({"nocs": {"root": str(copy), "format": "bop"}}, crop=crop).setup("fit")
    with pytest.raises(ValueError, match="sources.nocs.format: expected one of"):
        PoseDataModule({"nocs": {"root": str(copy), "format": "camera"}}, crop=crop)


def test_real_model_names_with_a_number_glued_to_the_category(tmp_path):
    # REAL275's train models include "bottle3_scene5_norm" and "mug2_scene3_norm".
    data = tmp_path / "data"
    depth = np.zeros((H, W), dtype=np.uint16)
    meta = "1 1 bottle3_scene5_norm\n2 6 mug2_scene3_norm\n"
    _write_image(data / "real_train" / "scene_5" / "0000", MASK, COORD, depth, meta)
    for model in ("bottle3_scene5_norm", "mug2_scene3_norm", "laptop_air_xin_norm"):
        _cube_obj(data / "obj_models" / "real_train" / f"{model}.obj", (0.04, 0.1, 0.04))
        (data / "obj_models" / "real_train" / f"{model}.txt").write_text("0.1 0.2 0.1\n")
    models = SceneDataset(data / "real_train").models
    categories = {model.name: model.category for model in models.values()}
    assert categories == {
        "bottle3_scene5_norm": "bottle",
        "laptop_air_xin_norm": "laptop",
        "mug2_scene3_norm": "mug",
    }
    bottle = next(m for m in models.values() if m.category == "bottle")
    assert bottle.symmetry.axis is not None  # the category's continuous symmetry about y


def test_evaluation_reads_the_split_that_training_read(tmp_path):
    from posenet.evaluation.run import _read_split

    depth = np.zeros((H, W), dtype=np.uint16)
    _write_image(tmp_path / "camera" / "val" / "00000" / "0000", MASK, COORD, depth, "")
    _write_image(tmp_path / "real" / "real_test" / "scene_1" / "0000", MASK, COORD, depth, "")
    settings: dict = {}
    assert _read_split(tmp_path / "camera", "test", None, settings) == "val"  # CAMERA25
    assert settings == {"split_read": "val"}
    settings = {}
    assert _read_split(tmp_path / "camera", "test", "train", settings) == "train"  # as named
    assert _read_split(tmp_path / "real", "test", None, {}) == "test"
    with pytest.raises(ValueError, match="data.split: the dataset .* has no split for 'val'"):
        _read_split(tmp_path / "real", "val", None, {})
