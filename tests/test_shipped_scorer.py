"""The shipped network (models/scorer/scorer.pt) on a scene it is asked to judge."""

import warnings

import numpy as np


def test_the_shipped_network_ranks_good_grasps_above_bad_ones():
    """One generated scene of the can (S1..S4 in the station, ground-truth labels): the shipped
    weights rank its hypotheses of P_G >= 0.8 above those of P_G < 0.2 (pairwise, as an AUC),
    and their best is a good grasp. Untrained weights rank at chance (AUC about 0.5)."""
    from apps.scenes import DEFAULT_SETTINGS, generate_scene
    from vhgrasp.learning.dataset import plan_scenes
    from vhgrasp.learning.scorer import DnnScorer
    from vhgrasp.perception.gpis import Gpis, GpisDataWarning

    spec = plan_scenes(["cylinder"], 1, seed=8, scenes_per_variant=1)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GpisDataWarning)
        record = generate_scene(spec)
        gpis = Gpis.fit(record["surface_points"].astype(float), record["surface_normals"].astype(float),
                        contacts=record["contact_points"].astype(float), config=DEFAULT_SETTINGS.gpis)
    labels = np.asarray(record["label"])
    scores = DnnScorer().score_poses(gpis, np.asarray(record["pose"], float))
    good, bad = scores[labels >= 0.8], scores[labels < 0.2]
    assert len(good) >= 5 and len(bad) >= 5
    assert (good[:, None] > bad[None, :]).mean() > 0.85
    assert labels[np.argmax(scores)] >= 0.8
