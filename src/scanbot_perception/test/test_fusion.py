"""TSDF fusion and the object map on analytic depth of a box room (no simulator needed)."""

import math

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree
from synthetic import MOUNT, base_pose, box_surface_samples, render

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_perception.config import ObjectMapConfig, TSDFConfig
from scanbot_perception.core.cloud import depth_normals, depth_to_cloud, transform_points
from scanbot_perception.core.object_map import (
    ObjectMap,
    observation_quality,
    pack_keys,
    unpack_keys,
)
from scanbot_perception.core.tsdf import TSDFFusion, export_ply

INTR = CameraIntrinsics.from_fov(80, 60, 70.0)
ROOM = ((-2.0, -1.5, 0.0), (2.0, 1.5, 2.5))
BOX = ((0.8, -0.3, 0.0), (1.3, 0.3, 0.8))
SMALL_TSDF = TSDFConfig(voxel_size_m=0.05, block_count=1500)


def _scan(n=16):
    """Camera poses turning on the spot at (−0.5, 0), with their depth and ids."""
    for k in range(n):
        T = base_pose(-0.5, 0.0, 2 * math.pi * k / n) @ MOUNT
        depth, ids = render(INTR, T, ROOM, [BOX])
        yield T, depth, ids


def test_tsdf_reconstructs_the_seen_surface():
    fusion = TSDFFusion(SMALL_TSDF)
    seen = []
    for T, depth, _ in _scan():
        fusion.integrate(depth, INTR, T)
        cloud = depth_to_cloud(depth, INTR, 0.1, SMALL_TSDF.max_depth_m)
        seen.append(transform_points(T, cloud.points))
    assert fusion.capacity_used < 1.0, "test sized to fit the preallocated blocks"
    surf = fusion.surface_points()
    assert len(surf) > 1000
    seen = np.concatenate(seen)
    # completeness on what the camera saw (SC at ε = 5 cm), and accuracy of the surface
    dist, _ = cKDTree(surf).query(seen[::7])
    completeness = float(np.mean(dist < 0.05))
    assert completeness >= 0.95, f"SC@5cm on seen surfaces {completeness:.3f} < 0.95"
    truth = np.concatenate([box_surface_samples(*ROOM, 0.02), box_surface_samples(*BOX, 0.02)])
    err, _ = cKDTree(truth).query(surf)
    assert np.median(err) < 0.02, f"median surface error {np.median(err):.3f} m"


def test_tsdf_ignores_invalid_and_far_depth_and_rejects_inf():
    fusion = TSDFFusion(SMALL_TSDF)
    T = base_pose(0, 0, 0) @ MOUNT
    assert fusion.integrate(np.full((60, 80), np.nan, np.float32), INTR, T) == 0
    assert fusion.surface_points().shape == (0, 3)
    bad = np.ones((60, 80), np.float32)
    bad[3, 3] = np.inf
    with pytest.raises(ValueError, match="inf"):
        fusion.integrate(bad, INTR, T)
    with pytest.raises(ValueError, match="shape"):
        fusion.integrate(np.ones((10, 10), np.float32), INTR, T)


def test_a_frame_with_every_return_at_or_beyond_max_depth_integrates_nothing():
    """A far open space (every pixel ≥ max_depth_m) made Open3D raise "No block is touched"
    and killed slam_fusion; found by the node fuzzer (test_fuzz_nodes.py)."""
    fusion = TSDFFusion(SMALL_TSDF)
    T = base_pose(0, 0, 0) @ MOUNT
    for d in (SMALL_TSDF.max_depth_m, SMALL_TSDF.max_depth_m + 0.5, 60.0):
        assert fusion.integrate(np.full((60, 80), d, np.float32), INTR, T) == 0
    assert fusion.frames == 0 and fusion.surface_points().shape == (0, 3)
    near = np.full((60, 80), SMALL_TSDF.max_depth_m, np.float32)
    near[20:40, 30:50] = 1.5  # one patch in range: integrated as before
    assert fusion.integrate(near, INTR, T) > 0 and fusion.frames == 1


def test_tsdf_surface_sits_on_the_pixels_that_saw_it():
    """Open3D's integration reads a voxel's pixel by truncating its projection; with the true
    principal point the surface landed half a pixel right of / below the returns that made it
    (0.45° at 128 px over 90°: the yaw bias every frame-to-model registration inherited,
    found by scripts/diag_registration_bias.py). A cross of valid pixels, columns and rows
    40–47 (their pixel centres span 39.5–47.5): its surface is centred on 43.5 in u and v."""
    intr = CameraIntrinsics.from_fov(128, 128, 90.0)
    fusion = TSDFFusion(TSDFConfig(voxel_size_m=0.02, block_count=4000))
    depth = np.full((128, 128), np.nan, np.float32)
    z = 2.013  # not on the voxel grid (a crossing exactly at a voxel centre is no crossing)
    depth[:, 40:48] = z
    depth[40:48, :] = z
    fusion.integrate(depth, intr, np.eye(4))
    pts = fusion.surface_points()
    pts = pts[np.abs(pts[:, 2] - z) < 0.05]
    u = pts[:, 0] / pts[:, 2] * intr.fx + intr.cx
    v = pts[:, 1] / pts[:, 2] * intr.fy + intr.cy
    column, row = (v < 35) | (v > 52), (u < 35) | (u > 52)  # the vertical / horizontal bar
    assert column.sum() > 100 and row.sum() > 100
    assert abs(u[column].mean() - 43.5) < 0.15
    assert abs(v[row].mean() - 43.5) < 0.15


def _observe(om, x):
    T = base_pose(x, 0.0, 0.0) @ MOUNT
    depth, ids = render(INTR, T, ROOM, [BOX])
    c = depth_to_cloud(depth, INTR, 0.1, 5.0, ids)
    normals = depth_normals(depth, INTR)[c.pixels[:, 0], c.pixels[:, 1]]
    return om.update(c.points, normals, c.instance, T)


def _by_key(om):
    n = len(om)
    return {
        int(k): (float(q), float(d), float(a))
        for k, q, d, a in zip(
            om.keys[:n], om.quality[:n], om.distance_m[:n], om.angle_rad[:n], strict=True
        )
    }


def test_object_map_best_observation_per_voxel():
    cfg = ObjectMapConfig()
    both = ObjectMap(cfg, initial_capacity=16)  # forces growth
    far, near = ObjectMap(cfg), ObjectMap(cfg)
    for x in (-1.5, 0.0):  # far (d ≈ 2.3–2.8 m) then near (d ≈ 0.8–1.3 m)
        _observe(both, x)
    _observe(far, -1.5)
    _observe(near, 0.0)
    assert both.instances().tolist() == [1]
    vox = both.voxels(1)
    # every voxel lies on the box surface
    truth = box_surface_samples(*BOX, 0.01)
    err, _ = cKDTree(truth).query(vox.centres)
    assert err.max() < 0.02 * math.sqrt(3)
    np.testing.assert_allclose(
        vox.quality, observation_quality(vox.distance_m, vox.angle_rad, cfg), rtol=1e-5
    )
    # each voxel keeps the better of its two observations, with that observation's d and ψ
    fb, nb, bb = _by_key(far), _by_key(near), _by_key(both)
    assert set(bb) == set(fb) | set(nb)
    common = set(fb) & set(nb)
    assert len(common) > 20
    for k in common:
        assert bb[k] == pytest.approx(max(fb[k], nb[k]), rel=1e-6)
    # seen only from far, a voxel keeps the far observation
    for k in set(fb) - set(nb):
        assert bb[k] == pytest.approx(fb[k], rel=1e-6)
    front = vox.centres[:, 0] < BOX[0][0] + 0.02
    assert np.median(vox.angle_rad[front]) < math.radians(25)  # front face seen head-on
    assert vox.hits.min() >= 1 and len(both) == len(vox.centres)


def test_object_map_range_limit_and_keys():
    cfg = ObjectMapConfig(max_range_m=1.0)
    om = ObjectMap(cfg)
    T = base_pose(-1.5, 0.0, 0.0) @ MOUNT  # box ≥ 2.3 m away: outside the valid range
    depth, ids = render(INTR, T, ROOM, [BOX])
    c = depth_to_cloud(depth, INTR, 0.1, 5.0, ids)
    n = depth_normals(depth, INTR)[c.pixels[:, 0], c.pixels[:, 1]]
    assert om.update(c.points, n, c.instance, T) == 0 and len(om) == 0
    ijk = np.array([[0, 0, 0], [-5, 7, 1_000_000], [-1_000_000, 3, -2]])
    np.testing.assert_array_equal(unpack_keys(pack_keys(ijk)), ijk)


def test_depth_normals_face_the_camera():
    T = base_pose(0, 0, 0) @ MOUNT
    depth, _ = render(INTR, T, ROOM, [])
    n = depth_normals(depth, INTR)
    # the far wall x = 2 seen head-on: normal ≈ −z of the camera
    assert n[30, 40, 2] < -0.99


def test_ply_export_coloured_by_instance_and_category(tmp_path):
    fusion = TSDFFusion(SMALL_TSDF)
    om = ObjectMap(ObjectMapConfig())
    for T, depth, ids in _scan(8):
        fusion.integrate(depth, INTR, T)
        c = depth_to_cloud(depth, INTR, 0.1, 5.0, ids)
        n = depth_normals(depth, INTR)[c.pixels[:, 0], c.pixels[:, 1]]
        om.update(c.points, n, c.instance, T)
    mesh_path = export_ply(
        tmp_path / "m.ply", fusion, om.centres(), om.instance[: len(om)], colour_by="instance"
    )
    mesh = o3d.io.read_triangle_mesh(str(mesh_path))
    assert len(mesh.triangles) > 1000 and mesh.has_vertex_colors()
    colours = np.unique(np.round(np.asarray(mesh.vertex_colors), 3), axis=0)
    assert len(colours) == 2, "unlabelled grey plus one colour for the box"
    cloud_path = export_ply(
        tmp_path / "c.ply", fusion, om.centres(), om.instance[: len(om)], {1: "table"},
        colour_by="category", geometry="cloud",
    )  # fmt: skip
    pcd = o3d.io.read_point_cloud(str(cloud_path))
    assert len(pcd.points) == len(fusion.surface_points()) and pcd.has_colors()
