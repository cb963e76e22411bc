"""Fast batched ray caster over a scene's axis-aligned boxes (numba, no pybullet in the loop).

Usage::

    caster = RayCaster(scene)
    depth, ids = caster.render(T_world_camera, intrinsics)   # (B, 4, 4) or (4, 4) poses
    # depth (B, H, W) float32 metres along the optical axis (REP-118), NaN = invalid/out of range
    # ids   (B, H, W) int32 instance id, 0 = wall/floor/ceiling/no return

Poses are ``T_world_camera`` in the optical convention (x right, y down, z forward). Geometry
is exact for boxes, the floor plane (z = 0) and the ceiling plane (z = wall height): the grid
(``cell_m``, default 0.5 m) only accelerates the search.

Two kernels:
- *level* cameras (optical y axis = world −z, i.e. no roll or tilt): one 2D march per image
  column through the grid; each box met gives the exact entry distance of every pixel of the
  column whose ray meets it (walls and furniture are vertical prisms, so a column's rays share
  the 2D path). This is the fast path used for training.
- any other pose: one 3D march per pixel (same exact box test, slower).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from scanbot_common.core.camera import CameraIntrinsics
from scanbot_sim_bridge.core.scene import Scene

LEVEL_TOL = 1e-6
#: Ring size of recently tested boxes in the column kernel (skips re-testing long walls).
RECENT = 16


@nb.njit(cache=True, inline="always")
def _slab2(px, py, hx, hy, x0, y0, x1, y1):
    """Ray p + t h vs rectangle: (t_enter, t_exit); t_exit < t_enter means a miss."""
    ta, tb = -1e30, 1e30
    if abs(hx) < 1e-12:
        if px < x0 or px > x1:
            return 1.0, -1.0
    else:
        a, b = (x0 - px) / hx, (x1 - px) / hx
        if a > b:
            a, b = b, a
        ta, tb = max(ta, a), min(tb, b)
    if abs(hy) < 1e-12:
        if py < y0 or py > y1:
            return 1.0, -1.0
    else:
        a, b = (y0 - py) / hy, (y1 - py) / hy
        if a > b:
            a, b = b, a
        ta, tb = max(ta, a), min(tb, b)
    return ta, tb


def _render_level(
    boxes, ids, cell_start, cell_items, ox, oy, cell, nx, ny, ceil_h,
    poses, fx, fy, cx, cy, W, H, max_t, out_t, out_id, scratch,
):  # fmt: skip
    """Column kernel; ``out_t``/``out_id`` are (B, W, H) so each column is contiguous."""
    B = poses.shape[0]
    yns = np.empty(H)
    for v in range(H):
        yns[v] = (v - cy) / fy
    for k in nb.prange(B * W):
        b = k // W
        u = k % W
        tbest = out_t[b, u]
        ibest = out_id[b, u]
        pxw, pyw, pz = poses[b, 0, 3], poses[b, 1, 3], poses[b, 2, 3]
        xn = (u - cx) / fx
        hx = xn * poses[b, 0, 0] + poses[b, 0, 2]
        hy = xn * poses[b, 1, 0] + poses[b, 1, 2]
        worst = 0.0
        for v in range(H):
            yn = yns[v]
            ibest[v] = 0
            if yn > 1e-12:
                tbest[v] = pz / yn
            elif yn < -1e-12:
                tbest[v] = (pz - ceil_h) / yn
            else:
                tbest[v] = np.inf
            worst = max(worst, tbest[v])
        ix = int(math.floor((pxw - ox) / cell))
        iy = int(math.floor((pyw - oy) / cell))
        if not (0 <= ix < nx and 0 <= iy < ny):
            continue
        sx = 1 if hx > 0 else -1
        sy = 1 if hy > 0 else -1
        if abs(hx) > 1e-12:
            tmx = (ox + (ix + (1 if hx > 0 else 0)) * cell - pxw) / hx
            tdx = cell / abs(hx)
        else:
            tmx, tdx = np.inf, np.inf
        if abs(hy) > 1e-12:
            tmy = (oy + (iy + (1 if hy > 0 else 0)) * cell - pyw) / hy
            tdy = cell / abs(hy)
        else:
            tmy, tdy = np.inf, np.inf
        # boxes spanning several cells are tested once per column: a small ring of recent ids
        recent = scratch[k]
        recent[:] = -1
        r_at = 0
        while True:
            c = iy * nx + ix
            changed = False
            for q in range(cell_start[c], cell_start[c + 1]):
                j = cell_items[q]
                dup = False
                for m in range(RECENT):
                    if recent[m] == j:
                        dup = True
                        break
                if dup:
                    continue
                recent[r_at] = j
                r_at = (r_at + 1) % RECENT
                ta, tb = _slab2(
                    pxw, pyw, hx, hy, boxes[j, 0], boxes[j, 1], boxes[j, 3], boxes[j, 4]
                )
                if tb < ta or tb <= 0.0 or ta >= worst:
                    continue
                if ta < 1e-6:
                    ta = 1e-6
                z0, z1 = boxes[j, 2], boxes[j, 5]
                # slopes y_n = (pz - z) / t of the rectangle's corners bound the pixel rows
                y_a, y_b = (pz - z0) / ta, (pz - z1) / ta
                y_c, y_d = (pz - z0) / tb, (pz - z1) / tb
                ylo = min(min(y_a, y_b), min(y_c, y_d))
                yhi = max(max(y_a, y_b), max(y_c, y_d))
                flo = cy + fy * ylo
                fhi = cy + fy * yhi
                if fhi < 0.0 or flo > H - 1:
                    continue
                v0 = max(0, int(math.ceil(flo - 1e-9)))
                v1 = min(H - 1, int(math.floor(fhi + 1e-9)))
                for v in range(v0, v1 + 1):
                    yn = yns[v]
                    if abs(yn) < 1e-12:
                        if pz < z0 or pz > z1:
                            continue
                        te = ta
                    else:
                        t0 = (pz - z0) / yn
                        t1 = (pz - z1) / yn
                        te = max(ta, min(t0, t1))
                        if te > min(tb, max(t0, t1)):
                            continue
                    if te < tbest[v]:
                        tbest[v] = te
                        ibest[v] = ids[j]
                        changed = True
            if changed:
                worst = 0.0
                for v in range(H):
                    worst = max(worst, tbest[v])
            # advance to the next cell unless every pixel already has a closer hit
            t_next = min(tmx, tmy)
            if t_next > worst or t_next > max_t:
                break
            if tmx < tmy:
                ix += sx
                tmx += tdx
            else:
                iy += sy
                tmy += tdy
            if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
                break


def _render_general(
    boxes, ids, cell_start, cell_items, ox, oy, cell, nx, ny, ceil_h,
    poses, fx, fy, cx, cy, W, H, max_t, out_t, out_id,
):  # fmt: skip
    B = poses.shape[0]
    for k in nb.prange(B * H):
        b = k // H
        v = k % H
        px, py, pz = poses[b, 0, 3], poses[b, 1, 3], poses[b, 2, 3]
        yn = (v - cy) / fy
        for u in range(W):
            xn = (u - cx) / fx
            dx = xn * poses[b, 0, 0] + yn * poses[b, 0, 1] + poses[b, 0, 2]
            dy = xn * poses[b, 1, 0] + yn * poses[b, 1, 1] + poses[b, 1, 2]
            dz = xn * poses[b, 2, 0] + yn * poses[b, 2, 1] + poses[b, 2, 2]
            best = np.inf
            bid = 0
            if dz < -1e-12:
                best = -pz / dz
            elif dz > 1e-12:
                best = (ceil_h - pz) / dz
            ix = int(math.floor((px - ox) / cell))
            iy = int(math.floor((py - oy) / cell))
            if 0 <= ix < nx and 0 <= iy < ny:
                sx = 1 if dx > 0 else -1
                sy = 1 if dy > 0 else -1
                if abs(dx) > 1e-12:
                    tmx = (ox + (ix + (1 if dx > 0 else 0)) * cell - px) / dx
                    tdx = cell / abs(dx)
                else:
                    tmx, tdx = np.inf, np.inf
                if abs(dy) > 1e-12:
                    tmy = (oy + (iy + (1 if dy > 0 else 0)) * cell - py) / dy
                    tdy = cell / abs(dy)
                else:
                    tmy, tdy = np.inf, np.inf
                while True:
                    c = iy * nx + ix
                    for q in range(cell_start[c], cell_start[c + 1]):
                        j = cell_items[q]
                        ta, tb = _slab2(
                            px, py, dx, dy, boxes[j, 0], boxes[j, 1], boxes[j, 3], boxes[j, 4]
                        )
                        if tb < ta or ta >= best:
                            continue
                        z0, z1 = boxes[j, 2], boxes[j, 5]
                        if abs(dz) < 1e-12:
                            if pz < z0 or pz > z1:
                                continue
                        else:
                            a, e = (z0 - pz) / dz, (z1 - pz) / dz
                            if a > e:
                                a, e = e, a
                            ta, tb = max(ta, a), min(tb, e)
                        if tb < ta or tb <= 0.0:
                            continue
                        te = max(ta, 0.0)
                        if te < best:
                            best = te
                            bid = ids[j]
                    t_next = min(tmx, tmy)
                    if t_next > best or t_next > max_t:
                        break
                    if tmx < tmy:
                        ix += sx
                        tmx += tdx
                    else:
                        iy += sy
                        tmy += tdy
                    if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
                        break
            out_t[b, v, u] = best
            out_id[b, v, u] = bid


# Parallel kernels for batches; serial twins for single frames, where a thread-pool launch costs
# more than it saves (and far more on a loaded machine).
_level_par = nb.njit(cache=True, parallel=True)(_render_level)
_level_ser = nb.njit(cache=True)(_render_level)
_general_par = nb.njit(cache=True, parallel=True)(_render_general)
_general_ser = nb.njit(cache=True)(_render_general)
#: Batches at least this large run on all numba threads.
PARALLEL_MIN_BATCH = 4


class RayCaster:
    """Exact depth and instance rendering of a :class:`Scene`; thread-parallel over the batch."""

    def __init__(self, scene: Scene, cell_m: float = 0.5):
        if not (math.isfinite(cell_m) and cell_m > 0):
            raise ValueError(f"cell_m: must be positive, got {cell_m}")
        self.scene = scene
        self.boxes = np.ascontiguousarray(scene.solid_boxes(), dtype=np.float64)
        self.ids = np.ascontiguousarray(scene.solid_instance_ids(), dtype=np.int32)
        self.ceiling_m = float(scene.wall_height_m)
        x0, y0, x1, y1 = scene.bounds_m
        if len(self.boxes):
            x0, y0 = min(x0, self.boxes[:, 0].min()), min(y0, self.boxes[:, 1].min())
            x1, y1 = max(x1, self.boxes[:, 3].max()), max(y1, self.boxes[:, 4].max())
        self.cell_m = float(cell_m)
        self.origin = (x0 - cell_m, y0 - cell_m)
        self.nx = int(math.ceil((x1 - self.origin[0]) / cell_m)) + 1
        self.ny = int(math.ceil((y1 - self.origin[1]) / cell_m)) + 1
        lists = [[] for _ in range(self.nx * self.ny)]
        for j, bx in enumerate(self.boxes):
            c0 = int(math.floor((bx[0] - self.origin[0]) / cell_m - 1e-9))
            c1 = int(math.floor((bx[3] - self.origin[0]) / cell_m + 1e-9))
            r0 = int(math.floor((bx[1] - self.origin[1]) / cell_m - 1e-9))
            r1 = int(math.floor((bx[4] - self.origin[1]) / cell_m + 1e-9))
            for r in range(max(0, r0), min(self.ny - 1, r1) + 1):
                for c in range(max(0, c0), min(self.nx - 1, c1) + 1):
                    lists[r * self.nx + c].append(j)
        self.cell_start = np.zeros(len(lists) + 1, np.int64)
        self.cell_start[1:] = np.cumsum([len(x) for x in lists])
        self.cell_items = np.asarray([j for x in lists for j in x], dtype=np.int64)
        if len(self.cell_items) == 0:
            self.cell_items = np.zeros(1, np.int64)

    def render(
        self,
        T_world_camera: np.ndarray,
        intrinsics: CameraIntrinsics,
        min_range_m: float = 0.0,
        max_range_m: float = 10.0,
        method: str = "auto",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Depth (B, H, W) float32 metres (NaN outside [min, max] range) and ids (B, H, W) int32.

        ``method``: 'auto' (column kernel for level poses, per-pixel otherwise), 'level'
        (error if a pose is not level) or 'general'.
        """
        poses = np.asarray(T_world_camera, dtype=np.float64)
        if poses.ndim == 2:
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"T_world_camera: expected (B, 4, 4) or (4, 4), got {poses.shape}")
        if not np.isfinite(poses).all():
            raise ValueError("T_world_camera: contains NaN or inf")
        if not (0.0 <= min_range_m < max_range_m and math.isfinite(max_range_m)):
            raise ValueError(
                f"range: need 0 ≤ min_range_m < max_range_m, got {min_range_m}, {max_range_m}"
            )
        if method not in ("auto", "level", "general"):
            raise ValueError(f"method: 'auto', 'level' or 'general', got {method!r}")
        poses = np.ascontiguousarray(poses)
        B, H, W = len(poses), intrinsics.height, intrinsics.width
        t = np.empty((B, H, W), np.float64)
        out_id = np.empty((B, H, W), np.int32)
        level = np.abs(poses[:, :3, 1] - [0.0, 0.0, -1.0]).max(axis=1) < LEVEL_TOL
        if method == "level" and not level.all():
            raise ValueError("method='level': some poses are tilted or rolled")
        if method == "general":
            level[:] = False
        # the farthest a ray can travel inside the scene bounds bounds the march
        ext = math.hypot(self.nx * self.cell_m, self.ny * self.cell_m)
        max_t = min(max_range_m, ext) + self.cell_m
        args = (
            self.boxes, self.ids, self.cell_start, self.cell_items, self.origin[0],
            self.origin[1], self.cell_m, self.nx, self.ny, self.ceiling_m,
        )  # fmt: skip
        cam = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, W, H, max_t)
        if level.any():
            n = int(level.sum())
            tt = np.empty((n, W, H))
            ii = np.empty((n, W, H), np.int32)
            kernel = _level_par if n >= PARALLEL_MIN_BATCH else _level_ser
            scratch = np.empty((n * W, RECENT), np.int64)
            kernel(*args, np.ascontiguousarray(poses[level]), *cam, tt, ii, scratch)
            t[level], out_id[level] = tt.transpose(0, 2, 1), ii.transpose(0, 2, 1)
        if not level.all():
            n = int((~level).sum())
            tt = np.empty((n, H, W))
            ii = np.empty((n, H, W), np.int32)
            kernel = _general_par if n >= PARALLEL_MIN_BATCH else _general_ser
            kernel(*args, np.ascontiguousarray(poses[~level]), *cam, tt, ii)
            t[~level], out_id[~level] = tt, ii
        bad = ~np.isfinite(t) | (t < min_range_m) | (t > max_range_m)
        depth = t.astype(np.float32)
        depth[bad] = np.nan
        out_id[bad] = 0
        return depth, out_id


# ------------------------------------------------------------------ point visibility


@nb.njit(cache=True)
def _segment_clear(boxes, cell_start, cell_items, ox, oy, cell, nx, ny, ax, ay, az, bx, by, bz):
    """True if the open segment a→b meets no box (exact slab test, grid march in xy)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    ix = int(math.floor((ax - ox) / cell))
    iy = int(math.floor((ay - oy) / cell))
    if not (0 <= ix < nx and 0 <= iy < ny):
        return True
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    if abs(dx) > 1e-12:
        tmx = (ox + (ix + (1 if dx > 0 else 0)) * cell - ax) / dx
        tdx = cell / abs(dx)
    else:
        tmx, tdx = np.inf, np.inf
    if abs(dy) > 1e-12:
        tmy = (oy + (iy + (1 if dy > 0 else 0)) * cell - ay) / dy
        tdy = cell / abs(dy)
    else:
        tmy, tdy = np.inf, np.inf
    while True:
        c = iy * nx + ix
        for q in range(cell_start[c], cell_start[c + 1]):
            j = cell_items[q]
            ta, tb = _slab2(ax, ay, dx, dy, boxes[j, 0], boxes[j, 1], boxes[j, 3], boxes[j, 4])
            if tb < ta:
                continue
            z0, z1 = boxes[j, 2], boxes[j, 5]
            if abs(dz) < 1e-12:
                if az < z0 or az > z1:
                    continue
            else:
                a, e = (z0 - az) / dz, (z1 - az) / dz
                if a > e:
                    a, e = e, a
                ta, tb = max(ta, a), min(tb, e)
            # a proper crossing strictly inside the segment (touching a face does not count)
            if tb - ta > 1e-9 and tb > 1e-9 and ta < 1.0 - 1e-9:
                return False
        t_next = min(tmx, tmy)
        if t_next >= 1.0:
            return True
        if tmx < tmy:
            ix += sx
            tmx += tdx
        else:
            iy += sy
            tmy += tdy
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
            return True


@nb.njit(cache=True, parallel=True)
def _observable_kernel(
    boxes, cell_start, cell_items, ox, oy, cell, nx, ny,
    pts, nrm, lattice, lat_ox, lat_oy, lat_res, cam_h, tan_half_vfov,
    min_r, max_r, min_cos, out,
):  # fmt: skip
    H, W = lattice.shape
    reach = int(math.ceil(max_r / lat_res)) + 1
    for k in nb.prange(len(pts)):
        px, py, pz = pts[k, 0], pts[k, 1], pts[k, 2]
        c0 = int(math.floor((px - lat_ox) / lat_res))
        r0 = int(math.floor((py - lat_oy) / lat_res))
        found = False
        for r in range(max(0, r0 - reach), min(H, r0 + reach + 1)):
            if found:
                break
            for c in range(max(0, c0 - reach), min(W, c0 + reach + 1)):
                if not lattice[r, c]:
                    continue
                cx = lat_ox + (c + 0.5) * lat_res
                cy = lat_oy + (r + 0.5) * lat_res
                vx, vy, vz = cx - px, cy - py, cam_h - pz
                hd = math.sqrt(vx * vx + vy * vy)
                d = math.sqrt(hd * hd + vz * vz)
                if d < min_r or d > max_r or d < 1e-9:
                    continue
                # inside the vertical field of view of a level camera (any heading)
                if abs(vz) > hd * tan_half_vfov:
                    continue
                # the face looks at the camera, not too obliquely
                if (vx * nrm[k, 0] + vy * nrm[k, 1] + vz * nrm[k, 2]) / d < min_cos:
                    continue
                if _segment_clear(boxes, cell_start, cell_items, ox, oy, cell, nx, ny,
                                  cx, cy, cam_h, px, py, pz):  # fmt: skip
                    found = True
                    break
        out[k] = found


def observable_points(
    caster: RayCaster,
    points: np.ndarray,
    outward_normals: np.ndarray,
    camera_cells: np.ndarray,
    cells_origin_xy_m: tuple[float, float],
    cells_resolution_m: float,
    camera_height_m: float,
    vfov_rad: float,
    min_range_m: float,
    max_range_m: float,
    max_incidence_rad: float,
    lift_m: float = 1e-3,
) -> np.ndarray:
    """(N,) bool: can a level camera at ``camera_height_m`` above some True cell of
    ``camera_cells`` (H, W bool, the robot positions) see each surface point — within
    [min, max] range, the vertical field of view, an incidence below ``max_incidence_rad``,
    with a clear line of sight through the scene's boxes. The point is lifted ``lift_m`` off
    its face along the normal so its own face does not hide it."""
    p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
    n = np.ascontiguousarray(np.asarray(outward_normals, np.float64).reshape(-1, 3))
    if len(p) != len(n):
        raise ValueError(f"points/outward_normals: lengths {len(p)} and {len(n)}")
    if not (0 <= min_range_m < max_range_m and 0 < vfov_rad < math.pi):
        raise ValueError("need 0 ≤ min_range_m < max_range_m and 0 < vfov_rad < π")
    lat = np.ascontiguousarray(np.asarray(camera_cells, bool))
    out = np.zeros(len(p), np.bool_)
    if len(p) == 0 or not lat.any():
        return out
    _observable_kernel(
        caster.boxes, caster.cell_start, caster.cell_items, caster.origin[0], caster.origin[1],
        caster.cell_m, caster.nx, caster.ny, p + lift_m * n, n, lat,
        float(cells_origin_xy_m[0]), float(cells_origin_xy_m[1]), float(cells_resolution_m),
        float(camera_height_m), math.tan(vfov_rad / 2.0), float(min_range_m),
        float(max_range_m), math.cos(max_incidence_rad), out,
    )  # fmt: skip
    return out
