"""Fig. 7-style PNGs (vhgrasp.evaluation.figures, systems.figures) on a small synthetic GPIS: the file is a
real image of the asked size, its colour scales are those of the drawn data, bad input is named."""

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from systems.layers import RunKnowledge
from vhgrasp.evaluation.figures import (MESH_RESOLUTION, drawn_hypotheses, grasp_figure, knowledge_figure,
                                        selected_index)
from vhgrasp.geometry import fibonacci_sphere
from vhgrasp.perception.gpis import Gpis

CENTRE = np.array([0.6, -0.2, 0.05])
RADIUS = 0.04
SIZE = (900, 600)


def approach_from_above(centre, tilt: float, yaw: float) -> np.ndarray:
    """A grasp pose at `centre` whose approach (z) points down, tilted by `tilt` towards `yaw`."""
    z = np.array([np.sin(tilt) * np.cos(yaw), np.sin(tilt) * np.sin(yaw), -np.cos(tilt)])
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    X = np.eye(4)
    X[:3, 0], X[:3, 1], X[:3, 2], X[:3, 3] = x, np.cross(z, x), z, centre
    return X


@pytest.fixture(scope="module")
def scene():
    """A sphere seen from -x only (its back uncertain), one touch on the back, 15 grasps from above."""
    directions = fibonacci_sphere(150)
    seen = directions[directions[:, 0] < 0.2]
    points, normals = CENTRE + RADIUS * seen, seen
    contact = CENTRE + [RADIUS, 0.0, 0.0]
    gpis = Gpis.fit(points, normals, contacts=[contact])
    rng = np.random.default_rng(4)
    poses = np.array([approach_from_above(CENTRE + [rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), RADIUS * 0.5],
                                          rng.uniform(0.0, 0.5), rng.uniform(0.0, np.pi)) for _ in range(15)])
    scores = rng.uniform(0.0, 1.0, 15)
    return SimpleNamespace(gpis=gpis, points=points, normals=normals, camera=CENTRE + [-0.5, 0.0, 0.2],
                           touch_lines=[(contact + [0.08, 0.0, 0.0], contact - [0.02, 0.0, 0.0])],
                           contacts=contact[None], poses=poses, scores=scores, success=scores > 0.5)


def draw(scene, path, **changes):
    arguments = dict(points=scene.points, normals=scene.normals, touch_lines=scene.touch_lines,
                     contacts=scene.contacts, poses=scene.poses, scores=scene.scores, success=scene.success,
                     selected=int(np.argsort(-scene.scores)[12]), title="sphere: 1 touch, test scorer",
                     camera_position=scene.camera, size_px=SIZE)
    arguments.update(changes)
    return grasp_figure(path, scene.gpis, **arguments)


def read_png(path) -> np.ndarray:
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return imread(path)


def test_the_png_is_a_drawn_image_of_the_asked_size(scene, tmp_path):
    figure = draw(scene, tmp_path / "fig7.png")
    assert figure.path == tmp_path / "fig7.png"
    image = read_png(figure.path)
    assert image.shape[:2] == (SIZE[1], SIZE[0])
    rgb = image[:, :, :3]
    not_white = np.any(rgb < 0.9, axis=2).mean()
    assert 0.05 < not_white < 0.9, f"{not_white:.1%} of the pixels drawn"
    # The viridis surface is there: dark purple (low std) and yellow-green (high std) pixels.
    assert np.any((rgb[:, :, 2] > 0.25) & (rgb[:, :, 1] < 0.15) & (rgb[:, :, 0] > 0.15))
    assert np.any((rgb[:, :, 0] > 0.6) & (rgb[:, :, 1] > 0.75) & (rgb[:, :, 2] < 0.3))
    # Atomic: no temporary file is left beside it.
    assert [p.name for p in tmp_path.iterdir()] == ["fig7.png"]


def test_the_colour_scales_are_the_std_of_the_mesh_and_the_scores_drawn(scene, tmp_path):
    figure = draw(scene, tmp_path / "fig7.png", top=5)
    vertices = np.asarray(scene.gpis.surface_mesh(MESH_RESOLUTION).vertices)
    std = np.sqrt(np.maximum(scene.gpis.variance(vertices), 0.0))
    assert figure.std_range == pytest.approx((std.min(), std.max()))
    assert figure.std_range[1] > 3 * figure.std_range[0], "the unseen back is far less certain than the front"
    best = np.sort(scene.scores)[::-1][:5]
    selected = int(np.argsort(-scene.scores)[12])
    drawn_scores = np.append(best, scene.scores[selected])  # the selected grasp ranks 13th, drawn as well
    assert figure.score_range == pytest.approx((drawn_scores.min(), drawn_scores.max()))
    assert list(figure.drawn) == list(np.argsort(-scene.scores)[:5]) + [selected]


def test_drawn_hypotheses_are_the_best_then_the_selected():
    scores = np.array([0.1, 0.9, 0.5, 0.7])
    assert list(drawn_hypotheses(scores, 2)) == [1, 3]
    assert list(drawn_hypotheses(scores, 2, selected=0)) == [1, 3, 0]
    assert list(drawn_hypotheses(scores, 2, selected=3)) == [1, 3]


@pytest.mark.parametrize("change, message", [
    (lambda s: {"scores": s.scores[:-1]}, r"scores \(14\) must match poses \(15\)"),
    (lambda s: {"success": s.success[:3]}, r"success \(3\) must match poses \(15\)"),
    (lambda s: {"normals": s.normals[:-2]}, r"normals .* must match points"),
    (lambda s: {"poses": s.poses[:, :3, :]}, r"poses must be \(H, 4, 4\)"),
    (lambda s: {"selected": 15}, r"selected index 15 is not one of the 15 poses"),
    (lambda s: {"touch_lines": [np.zeros(3)]}, r"touch_lines must be pairs"),
    (lambda s: {"contacts": np.zeros((2, 2))}, r"contacts must be \(N, 3\)"),
])
def test_mismatched_inputs_are_named(scene, tmp_path, change, message):
    with pytest.raises(ValueError, match=message):
        draw(scene, tmp_path / "bad.png", **change(scene))
    assert not any(tmp_path.iterdir()), "nothing written on bad input"


def test_an_estimate_alone_has_no_score_scale(scene, tmp_path):
    figure = grasp_figure(tmp_path / "estimate.png", scene.gpis, points=scene.points, normals=scene.normals,
                          size_px=SIZE)
    assert figure.score_range is None and len(figure.drawn) == 0
    assert read_png(figure.path).shape[:2] == (SIZE[1], SIZE[0])


def knowledge_of(scene, selected: int) -> RunKnowledge:
    camera_only = Gpis.fit(scene.points, scene.normals)
    return RunKnowledge(surface_points=scene.points, surface_normals=scene.normals, surface_time=0.5,
                        touch_lines=tuple(scene.touch_lines), touches_time=0.5, contacts=scene.contacts,
                        contacts_time=4.0, estimates=((0.5, camera_only), (6.0, scene.gpis)),
                        hypothesis_poses=scene.poses, hypothesis_scores=scene.scores, score_name="baseline",
                        hypotheses_time=6.0, selected_pose=scene.poses[selected], selected_time=6.0)


def test_knowledge_figure_draws_the_estimate_the_grasps_were_planned_on(scene, tmp_path):
    selected = int(np.argmax(scene.scores))
    knowledge = knowledge_of(scene, selected)
    assert selected_index(scene.poses, knowledge.selected_pose) == selected
    figure = knowledge_figure(tmp_path / "run.png", knowledge, size_px=SIZE)
    vertices = np.asarray(scene.gpis.surface_mesh(MESH_RESOLUTION).vertices)
    std = np.sqrt(np.maximum(scene.gpis.variance(vertices), 0.0))
    assert figure.std_range == pytest.approx((std.min(), std.max())), "the estimate with the touch"


def test_write_run_figure_judges_the_drawn_hypotheses_on_the_truth(scene, tmp_path):
    import trimesh

    from systems.figures import write_run_figure

    truth = trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)
    truth.apply_translation(CENTRE)
    selected = int(np.argsort(-scene.scores)[6])
    result = SimpleNamespace(report=SimpleNamespace(knowledge=knowledge_of(scene, selected)),
                             truth_at_selection=truth, outcome="lifted")
    run = write_run_figure(result, tmp_path / "run.png", top=3, object_name="sphere")
    assert list(run.figure.drawn) == [0, 1, 2, 3], "the best 3, then the selected 7th"
    assert run.truth_quality.shape == (4,) and np.all((0.0 <= run.truth_quality) & (run.truth_quality <= 1.0))
    assert list(run.success) == list(run.truth_quality >= 0.8)
    assert read_png(run.path).shape[:2] == (950, 1500)
    # Nothing selected (no truth): the figure without ground truth.
    result.truth_at_selection = None
    assert write_run_figure(result, tmp_path / "plain.png").success is None


def test_importing_the_figures_module_loads_no_matplotlib():
    probe = "import sys, vhgrasp.evaluation.figures; print('matplotlib' in sys.modules)"
    output = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert output.strip() == "False"
