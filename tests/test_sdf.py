"""The signed distance grid (`vhgrasp.grasping.sdf.ObjectSdf`): exact in the band, right sign everywhere."""

import numpy as np
import pytest
import trimesh

from vhgrasp.grasping.sdf import BAND_STEPS, MeshError, ObjectSdf


def _nodes(sdf: ObjectSdf) -> np.ndarray:
    axes = [sdf.origin[i] + sdf.spacing * np.arange(sdf.shape[i]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _band_and_far(values: np.ndarray, exact: np.ndarray, spacing: float):
    band = np.abs(exact) <= BAND_STEPS * spacing
    return band, ~band


@pytest.mark.parametrize("spacing", [0.002, 0.004])
def test_sphere_nodes_are_exact_in_the_band_and_signed_right_everywhere(spacing):
    radius = 0.04
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    sdf = ObjectSdf.from_mesh(sphere, spacing=spacing, cache=False)
    nodes = _nodes(sdf)
    # The mesh's own exact distance: the icosphere's faces lie inside the true sphere by
    # less than 0.1 mm, so compare with the faceted mesh (trimesh's closest points) near it.
    values = sdf.values.reshape(-1)
    analytic = np.linalg.norm(nodes, axis=1) - radius
    band, far = _band_and_far(values, analytic, spacing)
    assert np.all(np.sign(values[np.abs(analytic) > 2e-4]) == np.sign(analytic[np.abs(analytic) > 2e-4]))
    rng = np.random.default_rng(0)
    sample = rng.choice(np.flatnonzero(band), 400, replace=False)
    _, mesh_distance, _ = trimesh.proximity.closest_point(sphere, nodes[sample])
    assert np.abs(np.abs(values[sample]) - mesh_distance).max() < 2e-4  # the band accuracy
    assert np.abs(values[band] - analytic[band]).max() < 2e-4
    # Beyond the band: close to exact (they only size closing steps), within 2.5 grid steps
    # at the centre (the medial point, where interpolation cuts the cone's tip), never inside
    # the band.
    assert np.median(np.abs(values[far] - analytic[far])) < 0.05 * spacing
    assert np.abs(values[far] - analytic[far]).max() < 2.5 * spacing
    assert np.all(np.abs(values[far]) >= BAND_STEPS * spacing - 1e-12)


def test_box_band_is_exact_to_the_point_triangle_distance():
    half = np.array([0.03, 0.02, 0.04])
    box = trimesh.creation.box(2 * half)
    sdf = ObjectSdf.from_mesh(box, spacing=0.002, cache=False)
    nodes = _nodes(sdf)
    exact = np.linalg.norm(np.maximum(np.abs(nodes) - half, 0.0), axis=1) + np.minimum(
        np.max(np.abs(nodes) - half, axis=1), 0.0)
    values = sdf.values.reshape(-1)
    band, far = _band_and_far(values, exact, 0.002)
    assert np.abs(values[band] - exact[band]).max() < 1e-9
    assert np.all(np.sign(values[np.abs(exact) > 1e-9]) == np.sign(exact[np.abs(exact) > 1e-9]))


def test_non_convex_mesh_sign_and_band_distance():
    # A U-shaped block: the slot between its arms is outside, the arms inside.
    parts = [trimesh.creation.box((0.10, 0.06, 0.02), transform=trimesh.transformations.translation_matrix((0, 0, 0.01))),
             trimesh.creation.box((0.02, 0.06, 0.08), transform=trimesh.transformations.translation_matrix((-0.04, 0, 0.04))),
             trimesh.creation.box((0.02, 0.06, 0.08), transform=trimesh.transformations.translation_matrix((0.04, 0, 0.04)))]
    block = trimesh.boolean.union(parts)
    assert block.is_watertight
    sdf = ObjectSdf.from_mesh(block, spacing=0.002, cache=False)
    nodes = _nodes(sdf)
    values = sdf.values.reshape(-1)
    inside = block.contains(nodes)
    clear = np.abs(values) > 1e-6
    assert np.all((values[clear] < 0) == inside[clear])
    assert sdf.distance(np.array([[0.0, 0.0, 0.025]]))[0] == pytest.approx(0.005, abs=1e-6)  # in the slot
    rng = np.random.default_rng(1)
    band = np.flatnonzero(np.abs(values) <= BAND_STEPS * 0.002)
    sample = rng.choice(band, 500, replace=False)
    _, mesh_distance, _ = trimesh.proximity.closest_point(block, nodes[sample])
    assert np.abs(np.abs(values[sample]) - mesh_distance).max() < 2e-4


def test_inward_faces_and_degenerate_faces_give_the_same_field():
    box = trimesh.creation.box((0.05, 0.04, 0.03))
    reference = ObjectSdf.from_mesh(box, cache=False).values
    flipped = box.copy()
    flipped.invert()
    assert np.array_equal(ObjectSdf.from_mesh(flipped, cache=False).values, reference)
    # A zero-area face (a marching-cubes sliver) changes no distance.
    faces = np.vstack([box.faces, [[0, 0, 1]]])
    sliver = trimesh.Trimesh(box.vertices, faces, process=False)
    assert np.allclose(ObjectSdf._build(np.asarray(sliver.vertices), np.asarray(sliver.faces), 0.002, 0.015).values,
                       reference, atol=1e-12)


def test_nan_points_give_nan_and_outside_points_the_box_distance():
    sdf = ObjectSdf.from_mesh(trimesh.creation.box((0.05, 0.05, 0.05)))
    d = sdf.distance(np.array([[np.nan, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    assert np.isnan(d[0]) and d[1] == pytest.approx(0.475)
    g = sdf.gradient(np.array([[0.0, np.nan, 0.0]]))
    assert np.all(np.isnan(g))


def test_bad_meshes_are_named():
    with pytest.raises(MeshError, match="NaN"):
        ObjectSdf.from_mesh(trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]], process=False))
    with pytest.raises(MeshError, match="watertight"):
        ObjectSdf.from_mesh(trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]], process=False))


def test_the_narrow_surface_band_gives_the_same_level_surface_and_signs():
    """`band_steps=SURFACE_BAND_STEPS` (the skeleton's remesh) keeps every value marching cubes
    reads: the same vertices and faces, and the sign of every node, with fewer exact queries."""
    from skimage.measure import marching_cubes

    from vhgrasp.grasping.sdf import SURFACE_BAND_STEPS

    parts = [trimesh.creation.icosphere(subdivisions=3, radius=0.035),
             trimesh.creation.cylinder(radius=0.012, height=0.12,
                                       transform=trimesh.transformations.rotation_matrix(0.7, (1, 0, 0)))]
    mesh = trimesh.boolean.union(parts)
    assert mesh.is_watertight
    spacing = 0.005
    wide = ObjectSdf.from_mesh(mesh, spacing=spacing, cache=False)
    narrow = ObjectSdf.from_mesh(mesh, spacing=spacing, cache=False, band_steps=SURFACE_BAND_STEPS)
    changed = wide.values != narrow.values
    assert changed.any()  # the far nodes are the band's width or more, not the wide band's exact values
    assert np.all(np.abs(wide.values[changed]) > SURFACE_BAND_STEPS * spacing)
    assert np.array_equal(np.sign(wide.values), np.sign(narrow.values))
    for a, b in zip(marching_cubes(wide.values, 0.0)[:2], marching_cubes(narrow.values, 0.0)[:2]):
        assert np.array_equal(a, b)
    with pytest.raises(MeshError, match="band_steps"):
        ObjectSdf.from_mesh(mesh, spacing=spacing, cache=False, band_steps=1)
