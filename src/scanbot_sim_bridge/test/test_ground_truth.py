"""Ground truth from the scene: grids, surface area, samples, voxels, oracle queries."""

import math

import numpy as np
import pytest

from scanbot_common.core.grid import FREE, OCCUPIED, UNKNOWN
from scanbot_common.core.transforms import se2_to_matrix
from scanbot_sim_bridge.config import CameraConfig
from scanbot_sim_bridge.core import ground_truth as gt
from scanbot_sim_bridge.core.example_scenes import box_room, two_rooms
from scanbot_sim_bridge.core.scene import generate_scene


def test_free_space_of_a_known_room():
    s = box_room()
    g = gt.free_space_grid(s)
    assert g.resolution_m == 0.05
    free_m2 = (g.data == FREE).sum() * 0.05**2
    assert free_m2 == pytest.approx(12.0 - 1.0, abs=1e-9)
    assert gt.navigable_area_m2(s) == pytest.approx(11.0)
    r, c = g.world_to_cell([[2.0, 1.5]])[0]
    assert g.data[r, c] == OCCUPIED
    r, c = g.world_to_cell([[-0.4, -0.4]])[0]
    assert g.data[r, c] == UNKNOWN


def test_reachable_cells_keep_the_radius_and_the_door_connects():
    s = two_rooms()
    reach = gt.reachable_grid(s, 0.3)
    cells = np.argwhere(reach.data == FREE)
    xy = reach.cell_to_world(cells)
    rects = gt.collision_rects(s, 1.5)
    for x, y in xy[:: max(1, len(xy) // 300)]:
        assert not gt.footprint_collides(rects, x, y, 0.3 - 0.025)
    assert gt.unreachable_rooms(s, 0.3) == []
    assert gt.unreachable_rooms(s, 0.55) == [2], "a 1 m door does not pass a 1.1 m robot"


def test_room_labels():
    s = two_rooms()
    lab = gt.room_label_grid(s)
    g = gt.free_space_grid(s)
    (r1, c1), (r2, c2) = g.world_to_cell([[1.0, 1.0], [5.0, 2.8]])
    assert lab[r1, c1] == 1 and lab[r2, c2] == 2


def test_surface_area_of_a_known_room():
    s = box_room()
    m = gt.surface_mesh(s)
    by_kind = np.bincount(m.kind, weights=m.areas, minlength=3)
    assert by_kind[gt.KIND_FLOOR] == pytest.approx(11.0)
    assert by_kind[gt.KIND_WALL] == pytest.approx(14 * 2.5), "only the interior wall faces"
    assert by_kind[gt.KIND_OBJECT] == pytest.approx(5.0), "cube minus the face on the floor"
    assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0)


@pytest.mark.parametrize("split,seed", [("small", 0), ("medium", 2)])
def test_sampled_area_equals_the_summed_triangle_area(split, seed):
    s = generate_scene(split, seed)
    m = gt.surface_mesh(s)
    samples = gt.surface_samples(s, density_per_m2=100.0, seed=1)
    assert samples.weights_m2.sum() == pytest.approx(m.area_m2, rel=1e-9)
    per_inst = np.bincount(samples.instance, weights=samples.weights_m2)
    mesh_inst = np.bincount(m.instance, weights=m.areas, minlength=len(per_inst))
    np.testing.assert_allclose(per_inst, mesh_inst[: len(per_inst)], rtol=1e-9)
    # every sample lies on the surface of a solid box or on the floor
    b = s.solid_boxes()
    p = samples.points.astype(np.float64)[::7]
    on_floor = np.abs(p[:, 2]) < 1e-5
    d_out = np.maximum(np.maximum(b[None, :, :3] - p[:, None], p[:, None] - b[None, :, 3:]), 0)
    dist = np.linalg.norm(d_out, axis=2).min(axis=1)
    assert ((dist < 1e-4) | on_floor).all()
    # no visible face is inside another box (probe slightly outside along the normal)
    probe = p + 1e-3 * samples.normals[::7]
    inside = (
        (probe[:, None] > b[None, :, :3] + 1e-6) & (probe[:, None] < b[None, :, 3:] - 1e-6)
    ).all(-1)
    assert not inside.any(axis=1)[~on_floor].any()


def test_object_voxels_of_a_cube():
    s = box_room()
    v = gt.object_voxels(s, 0.02)
    c, n = v.of(7)
    # 5 faces of a 1 m cube: 5 × 50 × 50 voxels minus the shared edges/corners
    assert len(c) == 5 * 2500 - 4 * 50 - 4 * 49, f"{len(c)} voxels"
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    # every voxel centre is within half a voxel diagonal of the cube surface
    lo, hi = np.array([1.5, 1.0, 0.0]), np.array([2.5, 2.0, 1.0])
    inner = np.minimum(c - lo, hi - c).min(axis=1)
    assert (inner >= -1e-6).all() and (inner <= 0.02).all()
    top = c[:, 2] > 0.98
    assert np.allclose(
        n[top & (np.abs(c[:, 0] - 2) < 0.4) & (np.abs(c[:, 1] - 1.5) < 0.4)], [0, 0, 1]
    )


def test_oracle_queries():
    s = box_room()
    assert gt.is_navigable(s, 0.5, 0.5, 0.3)
    assert not gt.is_navigable(s, 0.2, 0.5, 0.3), "too close to the wall"
    assert not gt.is_navigable(s, 1.3, 1.5, 0.3), "overlaps the cube"
    assert not gt.is_navigable(s, -1.0, 1.0, 0.3), "outside"
    cam = CameraConfig(width_px=32, height_px=32, tilt_deg=20)
    looking = se2_to_matrix(0.5, 1.5, 0.0) @ cam.T_base_camera()
    away = se2_to_matrix(0.5, 1.5, math.pi) @ cam.T_base_camera()
    assert gt.is_visible(s, 7, looking, cam.intrinsics())
    assert not gt.is_visible(s, 7, away, cam.intrinsics())


def test_observable_object_voxels_of_known_faces():
    from scanbot_sim_bridge.core.scene import SceneObject

    s = box_room()
    # a shelf top at 2.0 m (above a level camera at 1.25 m: its top face is never seen) and the
    # cube's face against nothing; a thin box flush against the west wall hides its back face
    shelf = SceneObject(8, "shelf", 1, ((3.4, 0.2, 0.0, 3.8, 0.6, 2.0),))
    flush = SceneObject(9, "cabinet", 1, ((0.0, 2.0, 0.0, 0.4, 2.6, 0.8),))
    s = type(s)(**{**s.__dict__, "objects": (*s.objects, shelf, flush)})
    v = gt.object_voxels(s, 0.02)
    obs = gt.observable_object_voxels(s, v)
    c, n = v.centers, v.normals
    up = n[:, 2] > 0.99
    # the shelf's top face (z = 2.0) cannot be seen from 1.25 m; the cube top (1.0 m) can
    assert not obs[(v.instance == 8) & up].any()
    cube_top = (v.instance == 7) & up & (np.abs(c[:, 0] - 2.0) < 0.3)
    assert obs[cube_top].mean() > 0.95
    # the cube's side faces in open floor are visible; the flush box's face on the wall is not
    cube_side = (v.instance == 7) & (n[:, 0] < -0.99) & (c[:, 2] > 0.2)
    assert obs[cube_side].mean() > 0.95
    assert not obs[(v.instance == 9) & (n[:, 0] < -0.99)].any()
    assert 0.0 < obs.mean() < 1.0
