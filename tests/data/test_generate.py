"""The generator: same bytes whatever the worker count, resume, bad inputs, command line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import trimesh

from posenet.data.generate import generate_dataset, load_dataset_config

REPO = Path(__file__).resolve().parents[2]


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _small(tiny_config):
    return tiny_config(
        image_size=[48, 64],
        camera={"fx": 57.75, "fy": 57.75, "cx": 31.5, "cy": 23.5},
        scene={"min_visible_pixels": 5, "num_objects": [2, 3]},
        models={
            "source": "procedural",
            "categories": ["mug", "can", "camera"],
            "train_instances": 1,
            "test_instances": 1,
        },
    )


# Tests that start worker processes share one xdist worker (make test uses --dist loadgroup),
# so that two pools of spawned renderers do not fight over the two cores.
@pytest.mark.xdist_group("worker_pools")
def test_same_bytes_for_one_and_two_workers(tmp_path, tiny_config):
    config = _small(tiny_config)
    one = generate_dataset(
        config, tmp_path / "one", num_scenes=3, seed=7, workers=1, progress=False
    )
    two = generate_dataset(
        config, tmp_path / "two", num_scenes=3, seed=7, workers=2, progress=False
    )
    a, b = _files(one), _files(two)
    assert sorted(a) == sorted(b) and any(k.endswith("labels.npz") for k in a)
    assert a == b
    other = generate_dataset(config, tmp_path / "other", num_scenes=1, seed=8, progress=False)
    assert (other / "scenes/000000/rgb.png").read_bytes() != a["scenes/000000/rgb.png"]


def test_resume_replaces_an_interrupted_scene_and_extends(tmp_path, tiny_config):
    config = _small(tiny_config)
    reference = _files(
        generate_dataset(config, tmp_path / "ref", num_scenes=4, seed=1, progress=False)
    )
    root = tmp_path / "run"
    generate_dataset(config, root, num_scenes=2, seed=1, progress=False)
    # An interrupted write of scene 2: a temporary directory with a partial file.
    partial = root / "scenes" / ".tmp-000002-12345"
    partial.mkdir()
    (partial / "rgb.png").write_bytes(b"half a png")
    done = (root / "scenes" / "000000" / "meta.json").stat().st_mtime_ns
    generate_dataset(config, root, num_scenes=4, seed=1, progress=False)
    assert not partial.exists()
    assert (root / "scenes" / "000000" / "meta.json").stat().st_mtime_ns == done  # not re-rendered
    assert _files(root) == reference


@pytest.mark.xdist_group("worker_pools")
def test_resume_after_killing_the_command_line(tmp_path, tiny_config):
    config = _small(tiny_config)
    config_dir = tmp_path / "configs" / "dataset"
    shutil.copytree(REPO / "configs", tmp_path / "configs")
    (config_dir / "small.yaml").write_text(json.dumps(config))
    root = tmp_path / "killed"
    command = [
        sys.executable,
        "-m",
        "posenet.data.generate",
        "dataset=small",
        "num_scenes=20",
        f"output_dir={root}",
        "seed=3",
        "workers=1",
        "progress=false",
        f"hydra.searchpath=[file://{tmp_path / 'configs'}]",
    ]
    process = subprocess.Popen(
        command,
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and process.poll() is None:
            if len(list((root / "scenes").glob("0*"))) >= 2:
                break
            time.sleep(0.05)
        assert process.poll() is None, process.stderr.read().decode()
        process.kill()
    finally:
        process.wait()
    finished = sorted(p.name for p in (root / "scenes").iterdir() if not p.name.startswith("."))
    assert 2 <= len(finished) < 20
    generate_dataset(config, root, num_scenes=20, seed=3, progress=False)
    reference = generate_dataset(config, tmp_path / "ref", num_scenes=20, seed=3, progress=False)
    assert _files(root) == _files(reference)  # no scene lost, corrupt or different
    assert not (tmp_path / "outputs").exists()  # Hydra wrote nothing of its own


def test_bad_inputs_give_clear_errors(tmp_path, tiny_config):
    config = _small(tiny_config)
    with pytest.raises(ValueError, match="num_scenes"):
        generate_dataset(config, tmp_path / "a", num_scenes=0)
    with pytest.raises(ValueError, match="workers"):
        generate_dataset(config, tmp_path / "a", num_scenes=1, workers=0)
    bad = tiny_config(models={"source": "procedural", "categories": ["mug", "teapot"]})
    with pytest.raises(ValueError, match=r"models.categories.*teapot.*bottle"):
        generate_dataset(bad, tmp_path / "b", num_scenes=1)
    meshes = tiny_config(models={"source": "mesh_folder", "mesh_dir": str(tmp_path / "nowhere")})
    with pytest.raises(ValueError, match="models.mesh_dir.*nowhere"):
        generate_dataset(meshes, tmp_path / "c", num_scenes=1)
    with pytest.raises(ValueError, match="mesh_dir=<folder>"):
        generate_dataset(load_dataset_config("meshes"), tmp_path / "c", num_scenes=1)
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box().export(folder / "good.obj")
    (folder / "empty.obj").write_text("# no geometry\n")
    empty = tiny_config(models={"source": "mesh_folder", "mesh_dir": str(folder)})
    with pytest.raises(ValueError, match="empty.obj"):
        generate_dataset(empty, tmp_path / "d", num_scenes=1)
    with pytest.raises(ValueError, match="scene: unknown keys.*cameraa"):
        generate_dataset(tiny_config(scene={"cameraa": 1}), tmp_path / "e", num_scenes=1)
    generate_dataset(config, tmp_path / "f", num_scenes=1, seed=0, progress=False)
    with pytest.raises(ValueError, match="another config or seed"):
        generate_dataset(config, tmp_path / "f", num_scenes=1, seed=1, progress=False)


def test_dataset_configs_load():
    nocs = load_dataset_config("nocs")
    assert nocs["models"]["categories"] == ["bottle", "bowl", "camera", "can", "laptop", "mug"]
    assert nocs["image_size"] == [480, 640] and nocs["scene"]["num_objects"] == [3, 6]
    assert load_dataset_config("instance")["scene"]["layout"] == "random"
    assert load_dataset_config("meshes", mesh_dir="/data/m")["models"]["mesh_dir"] == "/data/m"
    with pytest.raises(ValueError, match="available"):
        load_dataset_config("imagenet")


def test_other_configs_generate(tmp_path, tiny_config):
    small = {
        "image_size": [48, 64],
        "camera": {"fx": 57.75, "fy": 57.75, "cx": 31.5, "cy": 23.5},
        "scene": {"min_visible_pixels": 5, "num_objects": [1, 2], "object_depth": [0.5, 0.7]},
    }
    instance = load_dataset_config("instance")
    instance.update(small, scene={**instance["scene"], **small["scene"]})
    root = generate_dataset(instance, tmp_path / "instance", num_scenes=2, progress=False)
    meta = json.loads((root / "scenes" / "000000" / "meta.json").read_text())
    assert meta["table_normal"] is None and meta["objects"]
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box((0.1, 0.05, 0.08)).export(folder / "box.ply")
    trimesh.creation.capsule(height=0.06, radius=0.03).export(folder / "capsule.obj")
    meshes = load_dataset_config("meshes", mesh_dir=str(folder))
    meshes.update(small, scene={**meshes["scene"], **small["scene"]})
    root = generate_dataset(meshes, tmp_path / "meshes_ds", num_scenes=2, progress=False)
    models = json.loads((root / "models" / "models.json").read_text())["models"]
    assert [m["name"] for m in models] == ["box", "capsule"]


def test_depth_sensor_and_background_images(tmp_path, tiny_config):
    import cv2
    import numpy as np

    from posenet.data import SceneDataset
    from posenet.geometry.camera import backproject_depth

    images = tmp_path / "backgrounds"
    images.mkdir()
    cv2.imwrite(str(images / "wall.png"), np.full((60, 80, 3), (10, 200, 30), np.uint8))  # BGR
    config = _small(tiny_config)
    config["depth_sensor"] = {"enabled": True}
    config["randomization"] = {"background_dir": str(images)}
    config["scene"]["table_half_size"] = [0.35, 0.35]  # small enough for the background to show
    root = generate_dataset(config, tmp_path / "noisy", num_scenes=1, progress=False)
    item = SceneDataset(root)[0]
    surface = item["depth_clean"] > 0
    assert np.all(item["depth"][~surface] == 0)
    assert np.any((item["depth"] == 0) & surface)  # dropout at edges
    noise = (item["depth"] - item["depth_clean"])[(item["depth"] > 0) & surface]
    assert 0.0005 < noise.std() < 0.01
    # the coordinates follow the clean depth, not the noisy one
    obj = item["objects"][0]
    visible = item["mask"] == obj["instance_id"]
    clean = (
        backproject_depth(item["depth_clean"].astype(np.float64), item["K"], visible) - obj["t"]
    ) @ obj["R"]
    assert np.abs(clean - item["coords"][visible]).max() < 1e-5
    empty = cv2.erode((~surface).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert empty.any() and np.all(item["rgb"][empty] == (30, 200, 10))  # the user's image, as RGB
    with pytest.raises(ValueError, match="randomization.background_dir"):
        generate_dataset(
            tiny_config(randomization={"background_dir": str(tmp_path / "none")}),
            tmp_path / "x",
            num_scenes=1,
        )


@pytest.mark.xdist_group("worker_pools")
def test_a_worker_that_cannot_start_raises_instead_of_hanging(tmp_path, tiny_config):
    from posenet.data.scene_format import SceneFormatError

    config = _small(tiny_config)
    root = generate_dataset(config, tmp_path / "broken", num_scenes=1, progress=False)
    mesh = sorted((root / "models").glob("*.ply"))[0]
    mesh.write_bytes(b"ply\ngarbage")
    with pytest.raises(SceneFormatError, match=mesh.name):
        generate_dataset(config, root, num_scenes=3, workers=2, progress=False)


def test_the_renderer_side_does_not_import_torch(tmp_path, tiny_config):
    # Every worker process imports these modules: without torch it starts about 2 s sooner.
    config_path = tmp_path / "config.json"
    config_path.write_text(json.dumps(_small(tiny_config)))
    code = (
        "import json, sys\n"
        "from posenet.data.generate import generate_dataset\n"
        f"generate_dataset(json.loads(open({str(config_path)!r}).read()), "
        f"{str(tmp_path / 'out')!r}, num_scenes=1, progress=False)\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)


def test_shards_merge_into_the_bytes_of_one_run(tmp_path, tiny_config):
    from posenet.data.shards import main as merge_main
    from posenet.data.shards import merge_shards, missing_scenes, parse_shard, shard_range

    config = _small(tiny_config)
    reference = generate_dataset(config, tmp_path / "one", num_scenes=5, seed=2, progress=False)
    shards = [
        generate_dataset(
            config, tmp_path / f"shard{i}", num_scenes=5, seed=2, progress=False, shard=f"{i}/3"
        )
        for i in range(3)
    ]
    held = [sorted(p.name for p in (s / "scenes").iterdir()) for s in shards]
    assert held == [["000000"], ["000001", "000002"], ["000003", "000004"]]
    assert missing_scenes(shards[1]) == [0, 3, 4]
    merged = tmp_path / "merged"
    assert merge_main([str(merged), str(shards[0]), str(shards[2])]) == 1  # scenes 1, 2 missing
    assert merge_main([str(merged), str(shards[1])]) == 0
    assert _files(merged) == _files(reference)
    # Merging into one of the shards works as well; shards of shared output_dir too.
    merge_shards(shards[1:], shards[0])
    assert _files(shards[0]) == _files(reference)
    shared = tmp_path / "shared"
    for i in (1, 0):
        generate_dataset(config, shared, num_scenes=5, seed=2, progress=False, shard=(i, 2))
    assert _files(shared) == _files(reference)
    assert [list(shard_range(f"{i}/2", 5)) for i in range(2)] == [[0, 1], [2, 3, 4]]
    for bad in ("2/2", "1", "a/b", "-1/2", (0, 0), "1/0"):
        with pytest.raises(ValueError, match="shard: expected 'i/n'"):
            parse_shard(bad)
    other = generate_dataset(
        config, tmp_path / "other", num_scenes=5, seed=3, progress=False, shard="0/3"
    )
    with pytest.raises(ValueError, match="shard of another dataset"):
        merge_shards([shards[1], other], tmp_path / "m2")
    with pytest.raises(ValueError, match="holds another dataset"):
        merge_shards([other], merged)


def test_a_shard_leaves_the_other_shards_scenes_in_progress_alone(tmp_path, tiny_config):
    from posenet.data.scene_format import remove_partial_scenes

    root = tmp_path / "ds"
    (root / "scenes" / ".tmp-000003-99").mkdir(parents=True)
    (root / "scenes" / ".tmp-000001-98").mkdir()
    assert remove_partial_scenes(root, range(0, 2)) == 1
    assert sorted(p.name for p in (root / "scenes").iterdir()) == [".tmp-000003-99"]
    assert remove_partial_scenes(root) == 1
