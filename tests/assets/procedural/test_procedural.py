"""Instances, ids, splits and the conventions every procedural category shares."""

from __future__ import annotations

import itertools
import json
import re

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets import procedural
from posenet.assets.categories import CATEGORIES, CATEGORY_IDS, SYMMETRIC_CATEGORIES
from posenet.assets.procedural import (
    MAX_INDEX,
    NUM_INSTANCES,
    TEST_EVERY,
    build_mesh,
    category_models,
    instance_indices,
    make_instance,
    sample_parameters,
    split_of,
)

from .conftest import instance_parts, instances


# ----------------------------------------------------------------------------- split and ids
def test_split_counts_and_rule():
    assert NUM_INSTANCES >= 50
    train, test, every = (
        instance_indices("train"),
        instance_indices("test"),
        instance_indices("all"),
    )
    assert len(train) == 48 and len(test) == 12 and every == list(range(NUM_INSTANCES))
    assert set(train).isdisjoint(test) and sorted(train + test) == every
    assert test == list(range(TEST_EVERY - 1, NUM_INSTANCES, TEST_EVERY))
    assert [split_of(i) for i in (0, 3, 4, 9, 10)] == ["train", "train", "test", "test", "train"]


def test_split_of_instances_matches_rule(category):
    for model in instances(category):
        index = int(model.name.rsplit("_", 1)[1])
        assert model.split == ("test" if index % 5 == 4 else "train")


def test_names_and_obj_ids_unique_across_categories():
    ids, names = [], []
    for category in CATEGORIES.values():
        for index, model in enumerate(instances(category)):
            assert model.name == f"{category}_{index:04d}"
            assert model.obj_id == 1000 * CATEGORY_IDS[category] + index + 1
            assert model.category == category
            ids.append(model.obj_id)
            names.append(model.name)
    assert min(ids) >= 1
    assert len(set(ids)) == len(ids) == 6 * NUM_INSTANCES
    assert len(set(names)) == len(names)


def test_category_models_orders_and_counts():
    test_models = category_models("can", "test", count=3)
    assert [m.name for m in test_models] == ["can_0004", "can_0009", "can_0014"]
    assert all(m.split == "test" for m in test_models)
    assert len(category_models("bowl", "all", count=5)) == 5
    train = category_models("laptop")
    assert len(train) == 48 and all(m.split == "train" for m in train)
    assert [int(m.name[-4:]) for m in train] == instance_indices("train")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"category": "cup"}, "bottle"),
        ({"category": "mug", "split": "val"}, "split"),
        ({"category": "mug", "count": 0}, "count"),
        ({"category": "mug", "split": "test", "count": 13}, "count"),
        ({"category": "mug", "count": 2.0}, "count"),
    ],
)
def test_category_models_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        category_models(**kwargs)


@pytest.mark.parametrize("index", [-1, MAX_INDEX + 1, 1.0, True])
def test_make_instance_bad_index(index):
    with pytest.raises(ValueError, match="index"):
        make_instance("mug", index)


def test_make_instance_unknown_category_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown name 'chair'.*'bottle'.*'mug'"):
        make_instance("chair", 0)


def test_indices_beyond_standard_set_are_unique():
    model = make_instance("mug", MAX_INDEX)
    assert model.obj_id == 6000 + MAX_INDEX + 1 < 7001
    assert model.split == split_of(MAX_INDEX)


# ----------------------------------------------------------------------------- determinism
def test_same_index_gives_identical_vertices(category):
    first, second = make_instance(category, 7), make_instance(category, 7)
    np.testing.assert_array_equal(first.mesh.vertices, second.mesh.vertices)
    np.testing.assert_array_equal(first.mesh.faces, second.mesh.faces)
    assert first.params == second.params


def test_seed_scheme_is_category_id_and_index():
    params = sample_parameters("bottle", np.random.default_rng([CATEGORY_IDS["bottle"], 5]))
    assert make_instance("bottle", 5).params == params


# ----------------------------------------------------------------------------- parameters
def test_params_json_floats_and_distinct(category):
    models = instances(category)
    vectors = []
    for model in models:
        assert all(type(v) is float for v in model.params.values())
        assert json.loads(json.dumps(model.params)) == model.params
        vectors.append(tuple(model.params.values()))
    assert len(set(vectors)) == len(vectors)


def test_instances_visibly_distinct(category):
    extents = np.array([m.extents for m in instances(category)])
    gaps = [np.abs(a - b).max() for a, b in itertools.combinations(extents, 2)]
    # Every pair differs by more than a millimetre in some bounding-box dimension, and the family
    # spreads: the largest dimension varies by more than 25 % between instances.
    assert min(gaps) > 1e-3
    largest = extents.max(axis=1)
    assert largest.max() / largest.min() > 1.25


def test_realistic_sizes(category):
    for model in instances(category):
        assert 0.04 < model.extents.max() < 0.45, model.name


def test_build_mesh_checks_params():
    params = make_instance("mug", 0).params
    with pytest.raises(ValueError, match="missing.*handle_reach"):
        build_mesh("mug", {k: v for k, v in params.items() if k != "handle_reach"})
    with pytest.raises(ValueError, match="wall_thickness"):
        build_mesh("mug", {**params, "wall_thickness": 0.5})
    with pytest.raises(ValueError, match="height"):
        build_mesh("mug", {**params, "height": float("nan")})
    with pytest.raises(ValueError, match="has_cap"):
        build_mesh("bottle", {**make_instance("bottle", 0).params, "has_cap": 0.5})


def test_build_mesh_reproduces_instance(category):
    model = make_instance(category, 2)
    np.testing.assert_array_equal(build_mesh(category, model.params).vertices, model.mesh.vertices)


_ROW = re.compile(r"^(\w+)\s+(?:([-\d.]+) \.\. ([-\d.]+)|p = ([\d.]+))\s", re.MULTILINE)


def test_docstring_tables_match_parameter_spaces(category):
    family = getattr(procedural, category)
    rows = {m.group(1): m.groups()[1:] for m in _ROW.finditer(family.__doc__)}
    space = family.PARAMETERS
    assert set(rows) == set(space.names)
    for name, (low, high) in space.ranges.items():
        assert (float(rows[name][0]), float(rows[name][1])) == (low, high), name
    for name, probability in space.features.items():
        assert float(rows[name][2]) == probability, name


# ----------------------------------------------------------------------------- mesh quality
def test_meshes_closed_outward_and_clean(category):
    for model, parts in zip(instances(category), instance_parts(category), strict=True):
        mesh = model.mesh
        assert mesh.is_watertight and mesh.is_winding_consistent, model.name
        assert all(part.is_volume and part.volume > 0 for part in parts), model.name
        assert mesh.area_faces.min() > 1e-10, model.name
        assert len(mesh.faces) <= 4000, (model.name, len(mesh.faces))
        assert len(np.unique(np.sort(mesh.faces, axis=1), axis=0)) == len(mesh.faces), model.name


def test_outward_normals_point_away_from_interior(category):
    # Independent of the signed volume: a point just off a face along its normal lies outside
    # the part, a point just behind it inside. Parts overlap, so each is tested on its own.
    rng = np.random.default_rng(0)
    for part in instance_parts(category)[0]:
        faces = rng.choice(len(part.faces), size=min(100, len(part.faces)), replace=False)
        centres, normals = part.triangles_center[faces], part.face_normals[faces]
        assert np.mean(~part.contains(centres + 2e-4 * normals)) > 0.97
        # Thin walls can put a point behind a face into the air beyond the wall; most are in.
        assert np.mean(part.contains(centres - 2e-4 * normals)) > 0.9


# ----------------------------------------------------------------------------- canonical frame
def test_nocs_in_unit_cube_and_round_trip(category):
    for model in instances(category)[:10]:
        vertices = np.asarray(model.mesh.vertices)
        nocs = model.to_nocs(vertices)
        assert nocs.min() >= -1e-12 and nocs.max() <= 1 + 1e-12
        np.testing.assert_allclose(
            nocs.min(axis=0), 0.5 - 0.5 * model.extents / model.diagonal, atol=1e-12
        )
        np.testing.assert_allclose(model.from_nocs(nocs), vertices, atol=1e-12)
        for dtype in (np.float32, np.float64):
            points = model.sample_points(100).astype(dtype)
            np.testing.assert_allclose(model.from_nocs(model.to_nocs(points)), points, atol=1e-6)


def test_bounding_box_centre(category):
    for model in instances(category):
        if category == "mug":
            assert model.center[0] < -0.005
            np.testing.assert_allclose(model.center[1:], 0.0, atol=1e-12)
        else:
            np.testing.assert_allclose(model.center, 0.0, atol=1e-12)


def test_symmetry_matches_geometry(category):
    """Rotating surface points by the model's symmetry keeps them on the surface."""
    model = instances(category)[1]
    expected_symmetric = category in SYMMETRIC_CATEGORIES
    assert model.symmetry.kind == ("continuous" if expected_symmetric else "none")
    if expected_symmetric:
        np.testing.assert_allclose(model.symmetry.axis, [0.0, 1.0, 0.0])
    points = model.sample_points(300, seed=1)
    moved = Rotation.from_euler("y", 1.234).apply(points)
    _, distance, _ = trimesh.proximity.closest_point(model.mesh, moved)
    if expected_symmetric:
        # Polygonal rings are symmetric only up to their chord error (40 segments).
        assert distance.max() < 0.6e-3
    else:
        assert distance.max() > 5e-3


def _parameter_box_corners(category: str, count: int) -> list[dict[str, float]]:
    """All-low, all-high and ``count`` random corners of a family's parameter box."""
    space = getattr(procedural, category).PARAMETERS
    rng = np.random.default_rng(CATEGORY_IDS[category])
    corners = [
        {**{n: lo for n, (lo, _) in space.ranges.items()}, **dict.fromkeys(space.features, 0.0)},
        {**{n: hi for n, (_, hi) in space.ranges.items()}, **dict.fromkeys(space.features, 1.0)},
    ]
    for _ in range(count):
        corner = {n: (lo, hi)[rng.integers(2)] for n, (lo, hi) in space.ranges.items()}
        corner.update({n: float(rng.integers(2)) for n in space.features})
        corners.append(corner)
    return corners


def test_parameter_box_corners_build_valid_meshes(category):
    # The extremes of every range, in any combination, still give a closed, clean mesh: the
    # families' clipping rules hold beyond the sampled instances.
    for params in _parameter_box_corners(category, 24):
        mesh = build_mesh(category, params)
        assert mesh.is_watertight and mesh.is_winding_consistent, params
        assert mesh.area_faces.min() > 1e-10 and len(mesh.faces) <= 4000, params
