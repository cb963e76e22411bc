"""The accelerated ray caster equals a brute-force ray/box reference on random box worlds."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_sim_bridge.config import CameraConfig
from scanbot_sim_bridge.core.raycast import RayCaster
from scanbot_sim_bridge.core.scene import Pose2D, Room, Scene, SceneObject

CEIL = 2.6


def brute_force(boxes, ids, T, intr: CameraIntrinsics):
    """Nearest hit over every box, the floor and the ceiling, for every pixel (numpy)."""
    d = intr.rays().reshape(-1, 3).astype(np.float64) @ T[:3, :3].T  # optical z = 1 → t = depth
    o = T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t_lo = (boxes[None, :, :3] - o) / d[:, None, :]
        t_hi = (boxes[None, :, 3:] - o) / d[:, None, :]
        inside = (o >= boxes[:, :3]) & (o <= boxes[:, 3:])
        par = d[:, None, :] == 0
        t0 = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t_lo, t_hi))
        t1 = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t_lo, t_hi))
        enter, leave = t0.max(-1), t1.min(-1)
        hit = (enter <= leave) & (leave > 0)
        t_box = np.where(hit, np.maximum(enter, 0), np.inf)
        t_plane = np.where(
            d[:, 2] < 0, -o[2] / d[:, 2], np.where(d[:, 2] > 0, (CEIL - o[2]) / d[:, 2], np.inf)
        )
    k = np.argmin(t_box, axis=1) if len(boxes) else np.zeros(len(d), int)
    tb = t_box[np.arange(len(d)), k] if len(boxes) else np.full(len(d), np.inf)
    t = np.minimum(tb, t_plane)
    inst = np.where((tb <= t_plane) & np.isfinite(tb), ids[k] if len(boxes) else 0, 0)
    # rays that only graze a box edge are hit or missed depending on rounding: ambiguous
    near = (np.abs(leave - enter) < 1e-6) & (leave > 1e-9)
    graze = near.any(axis=1) if len(boxes) else np.zeros(len(d), bool)
    shape = (intr.height, intr.width)
    return t.reshape(shape), inst.reshape(shape), t_box, graze.reshape(shape)


box = st.tuples(
    st.floats(-4, 4), st.floats(-4, 4), st.floats(0, 2.0),
    st.floats(0.05, 3), st.floats(0.05, 3), st.floats(0.05, 1.5),
)  # fmt: skip


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(box, min_size=1, max_size=25),
    st.floats(-math.pi, math.pi),
    st.sampled_from([0.0, 0.0, 15.0, -30.0]),
    st.floats(0.5, 1.8),
)
def test_matches_brute_force(raw, yaw, tilt, height):
    boxes = np.array([[x, y, z, x + w, y + d, min(z + h, CEIL)] for x, y, z, w, d, h in raw])
    boxes = np.round(boxes, 3)
    boxes = boxes[boxes[:, 5] > boxes[:, 2] + 1e-3]
    # the camera stands at (0, 0, height): drop boxes that contain it or whose faces pass within
    # 1 cm of it (a camera on a face plane is a degenerate case no robot meets)
    cam_pt = np.array([0.0, 0.0, height])
    near_plane = (np.abs(boxes[:, :3] - cam_pt) < 0.01) | (np.abs(boxes[:, 3:] - cam_pt) < 0.01)
    inside = ((boxes[:, :3] <= cam_pt) & (boxes[:, 3:] >= cam_pt)).all(axis=1)
    boxes = boxes[~inside & ~near_plane.any(axis=1)]
    objects = tuple(SceneObject(i + 1, "box", 0, (tuple(b),)) for i, b in enumerate(boxes))
    scene = Scene(CEIL, (-6.0, -6.0, 6.0, 6.0), (Room(1, "r", (-6.0, -6.0, 6.0, 6.0)),), (), (),
                  objects, Pose2D(0.0, 0.0, 0.0))  # fmt: skip
    cam = CameraConfig(width_px=17, height_px=13, hfov_deg=100, height_m=height, tilt_deg=tilt)
    intr = cam.intrinsics()
    T = se2_to_matrix(0.0, 0.0, yaw) @ cam.T_base_camera()
    depth, ids = RayCaster(scene, cell_m=0.7).render(T, intr, 0.0, 50.0)
    ref_t, ref_id, t_box, graze = brute_force(
        scene.solid_boxes(), scene.solid_instance_ids(), T, intr
    )
    ok = np.isfinite(ref_t) & (ref_t <= 50.0)
    np.testing.assert_array_equal(np.isfinite(depth[0])[~graze], ok[~graze])
    sure = ok & ~graze
    np.testing.assert_allclose(depth[0][sure], ref_t[sure], rtol=1e-5, atol=1e-5)
    # ids may differ only where two surfaces are hit at the same distance (a tie)
    srt = np.sort(np.concatenate([t_box, np.full((len(t_box), 2), np.inf)], axis=1), axis=1)
    with np.errstate(invalid="ignore"):  # inf − inf where a pixel meets no box
        tie = (np.abs(srt[:, 1] - srt[:, 0]) < 1e-6).reshape(ref_t.shape)
        plane_tie = np.abs(srt[:, 0].reshape(ref_t.shape) - ref_t) < 1e-6
    differ = (ids[0] != ref_id) & ~tie & ~(plane_tie & (ref_id == 0)) & ~graze
    assert not differ.any(), f"{int(differ.sum())} ids differ"
