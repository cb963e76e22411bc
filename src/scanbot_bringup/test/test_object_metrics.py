"""OC/OQ: ground truth and observations keyed the same way; the observable denominator."""

import numpy as np
import pytest

from scanbot_bringup.core import metrics
from scanbot_perception.config import ObjectMapConfig
from scanbot_perception.core.object_map import ObjectMap
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.scene import generate_scene


def _observe_every_face_point(scene, shift_m: float) -> ObjectMap:
    """Every GT object face point "observed" exactly (moved ``shift_m`` along its outward
    normal), each face from a camera 1 m in front of it."""
    pts, nr, ids = gt.object_face_points(scene, 0.01)
    p = pts + shift_m * nr
    om = ObjectMap(ObjectMapConfig())
    axis = np.argmax(np.abs(nr), 1)
    rows = np.arange(len(p))
    face = np.stack([ids, axis, np.sign(nr[rows, axis]), np.round(p[rows, axis], 4)], 1)
    _, group = np.unique(face, axis=0, return_inverse=True)
    for g in range(group.max() + 1):
        m = group == g
        cam = p[m].mean(0) + nr[m][0] * 1.0
        T = np.eye(4)
        T[:3, 3] = cam
        om.update(p[m] - cam, nr[m], ids[m], T)
    return om


@pytest.mark.parametrize("shift_m", [0.0, 1e-6, -1e-6])
def test_a_perfect_observation_of_every_object_point_gives_full_oc(shift_m):
    # the measurement: OC 0.826 exact, 0.679 1 µm outward, 0.999 1 µm inward — the
    # GT keyed the solid side of each face, the object map a plain floor
    scene = generate_scene("small", 100_000)
    vox = gt.object_voxels(scene)
    om = _observe_every_face_point(scene, shift_m)
    s = metrics.object_scores(vox.centers, vox.instance, om.centres(), om.instance[: om.size],
                              om.quality[: om.size])  # fmt: skip
    assert s.oc >= 0.99, f"OC {s.oc:.3f} with every point observed (shift {shift_m})"
    obs = gt.observable_object_voxels(scene, vox)
    s2 = metrics.object_scores(vox.centers, vox.instance, om.centres(), om.instance[: om.size],
                               om.quality[: om.size], observable=obs)  # fmt: skip
    assert s2.oc >= 0.99


def test_observable_mask_restricts_the_denominator():
    c = np.array([[0.01, 0.01, 0.01], [0.03, 0.01, 0.01], [0.05, 0.01, 0.01]])
    inst = np.array([1, 1, 2])
    obs_c, obs_i, obs_q = c[:1], np.array([1]), np.array([0.5])
    all_ = metrics.object_scores(c, inst, obs_c, obs_i, obs_q)
    assert all_.oc == pytest.approx(1 / 3)
    only = metrics.object_scores(c, inst, obs_c, obs_i, obs_q, observable=[True, False, False])
    assert only.oc == 1.0 and only.oq == 0.5 and set(only.per_instance_oc) == {1}
    with pytest.raises(ValueError, match="observable"):
        metrics.object_scores(c, inst, obs_c, obs_i, obs_q, observable=[True, False])
    with pytest.raises(ValueError, match="no GT voxel"):
        metrics.object_scores(c, inst, obs_c, obs_i, obs_q, observable=[False] * 3)
