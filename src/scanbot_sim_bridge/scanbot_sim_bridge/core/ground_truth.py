"""Ground truth computed from the scene geometry (never from renders), for evaluation and training.

- :func:`free_space_grid`: GT free space of the MC metric (evaluation.md): 5 cm cells inside the
  building (rooms and door gaps) not covered by walls or object footprints → FREE (0); walls and
  footprints → OCCUPIED (100); outside → UNKNOWN (−1). A :class:`GridMap` in the map frame.
- :func:`reachable_grid`: cells where the robot centre can be for a footprint radius, connected
  to the start (FREE), everything else OCCUPIED/UNKNOWN. :func:`navigable_area_m2` measures the
  free space connected to the start; the split ranges apply to it.
- :func:`room_label_grid`: room id per cell (0 = none).
- :func:`surface_mesh` / :func:`surface_samples`: the visible surface (walls, floor, objects) as
  triangles, and area-weighted samples on it (weights sum to the mesh area) for SC.
- :func:`object_voxels`: per-object 2 cm surface voxels with outward normals for OC and OQ.
- :func:`is_navigable`, :func:`is_visible`: oracle queries for feasibility labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scanbot_common.core.grid import FREE, OCCUPIED, UNKNOWN, GridMap
from scanbot_common.core.voxel_keys import inset_along_normal, surface_voxel_index
from scanbot_sim_bridge.core.scene import Scene

GT_RESOLUTION_M = 0.05
VOXEL_SIZE_M = 0.02
#: Extra border around the scene bounds in the grids (metres).
GRID_MARGIN_M = 0.25


def grid_geometry(scene: Scene, resolution_m: float = GT_RESOLUTION_M):
    """(origin_xy, height, width) of the scene grids: bounds plus a margin, cell-aligned."""
    x0, y0, x1, y1 = scene.bounds_m
    ox = math.floor((x0 - GRID_MARGIN_M) / resolution_m) * resolution_m
    oy = math.floor((y0 - GRID_MARGIN_M) / resolution_m) * resolution_m
    w = int(math.ceil((x1 + GRID_MARGIN_M - ox) / resolution_m))
    h = int(math.ceil((y1 + GRID_MARGIN_M - oy) / resolution_m))
    return (ox, oy), h, w


def _rect_cells(rect, origin, res, shape):
    """Row/col slices of the cells whose centres lie inside ``rect`` [x0, y0, x1, y1]."""
    x0, y0, x1, y1 = rect
    c0 = max(0, math.ceil((x0 - origin[0]) / res - 0.5))
    c1 = min(shape[1], math.floor((x1 - origin[0]) / res - 0.5) + 1)
    r0 = max(0, math.ceil((y0 - origin[1]) / res - 0.5))
    r1 = min(shape[0], math.floor((y1 - origin[1]) / res - 0.5) + 1)
    return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))


def _fill(mask, rects, origin, res, value=True):
    for r in rects:
        rs, cs = _rect_cells(r, origin, res, mask.shape)
        mask[rs, cs] = value
    return mask


def interior_mask(scene: Scene, resolution_m: float = GT_RESOLUTION_M) -> np.ndarray:
    """(H, W) bool: floor inside the building (rooms and door gaps)."""
    origin, h, w = grid_geometry(scene, resolution_m)
    mask = np.zeros((h, w), bool)
    _fill(mask, [r.rect_m for r in scene.rooms], origin, resolution_m)
    _fill(mask, [d.rect_m for d in scene.doors], origin, resolution_m)
    return mask


def obstacle_mask(scene: Scene, resolution_m: float = GT_RESOLUTION_M) -> np.ndarray:
    """(H, W) bool: walls standing on the floor (not lintels) and object footprints (bounding
    rectangles)."""
    origin, h, w = grid_geometry(scene, resolution_m)
    mask = np.zeros((h, w), bool)
    floor_walls = [(b[0], b[1], b[3], b[4]) for b in scene.walls_m if b[2] <= 1e-6]
    _fill(mask, floor_walls, origin, resolution_m)
    for o in scene.objects:
        b = o.bounds()
        _fill(mask, [(b[0], b[1], b[3], b[4])], origin, resolution_m)
    return mask


def _grid(scene, data, resolution_m) -> GridMap:
    origin, _, _ = grid_geometry(scene, resolution_m)
    return GridMap(data.astype(np.int8), resolution_m, origin, 0.0, "map")


def free_space_grid(scene: Scene, resolution_m: float = GT_RESOLUTION_M) -> GridMap:
    """GT free space (MC denominator): FREE inside, OCCUPIED walls/footprints, UNKNOWN outside."""
    inside = interior_mask(scene, resolution_m)
    obst = obstacle_mask(scene, resolution_m)
    data = np.full(inside.shape, UNKNOWN, np.int8)
    data[inside] = FREE
    data[obst] = OCCUPIED
    return _grid(scene, data, resolution_m)


def _start_cell(grid: GridMap, scene: Scene) -> tuple[int, int]:
    r, c = grid.world_to_cell([[scene.start.x_m, scene.start.y_m]])[0]
    return int(r), int(c)


def _component(mask: np.ndarray, rc: tuple[int, int]) -> np.ndarray:
    r, c = rc
    if not (0 <= r < mask.shape[0] and 0 <= c < mask.shape[1]) or not mask[r, c]:
        return np.zeros_like(mask)
    labels, _ = ndimage.label(mask)  # 4-connected
    return labels == labels[r, c]


def navigable_area_m2(scene: Scene, resolution_m: float = GT_RESOLUTION_M) -> float:
    """Area (m²) of GT free space connected to the start cell: the split criterion."""
    grid = free_space_grid(scene, resolution_m)
    comp = _component(grid.data == FREE, _start_cell(grid, scene))
    return float(comp.sum()) * resolution_m**2


def clearance_m(scene: Scene, resolution_m: float = GT_RESOLUTION_M) -> tuple[GridMap, np.ndarray]:
    """(free grid, (H, W) float distance in metres from each cell centre to the nearest
    non-free cell's edge); 0 on non-free cells."""
    grid = free_space_grid(scene, resolution_m)
    free = grid.data == FREE
    dist = ndimage.distance_transform_edt(free) * resolution_m - 0.5 * resolution_m
    return grid, np.where(free, np.maximum(dist, 0.0), 0.0)


def reachable_grid(
    scene: Scene, robot_radius_m: float, resolution_m: float = GT_RESOLUTION_M
) -> GridMap:
    """FREE where the robot centre can be (clearance ≥ radius) and is connected to the start."""
    if not (math.isfinite(robot_radius_m) and robot_radius_m >= 0):
        raise ValueError(f"robot_radius_m: must be ≥ 0, got {robot_radius_m}")
    grid, clear = clearance_m(scene, resolution_m)
    ok = clear >= robot_radius_m
    comp = _component(ok, _start_cell(grid, scene))
    data = np.where(grid.data == UNKNOWN, UNKNOWN, OCCUPIED).astype(np.int8)
    data[comp] = FREE
    return GridMap(data, resolution_m, grid.origin_xy_m, 0.0, "map")


def room_label_grid(scene: Scene, resolution_m: float = GT_RESOLUTION_M) -> np.ndarray:
    """(H, W) int32 room id per cell of the scene grid (0 = walls, door gaps, outside)."""
    origin, h, w = grid_geometry(scene, resolution_m)
    lab = np.zeros((h, w), np.int32)
    for r in scene.rooms:
        rs, cs = _rect_cells(r.rect_m, origin, resolution_m, lab.shape)
        lab[rs, cs] = r.id
    return lab


def unreachable_rooms(
    scene: Scene, robot_radius_m: float, resolution_m: float = GT_RESOLUTION_M
) -> list[int]:
    """Ids of rooms with no cell the robot centre can reach from the start."""
    reach = reachable_grid(scene, robot_radius_m, resolution_m).data == FREE
    lab = room_label_grid(scene, resolution_m)
    reached = set(np.unique(lab[reach]).tolist())
    return [r.id for r in scene.rooms if r.id not in reached]


# ------------------------------------------------------------------ oracle queries


def footprint_collides(boxes_xy: np.ndarray, x: float, y: float, radius_m: float) -> bool:
    """True if a disc (x, y, radius) overlaps any rectangle of ``boxes_xy`` (N, 4)."""
    if len(boxes_xy) == 0:
        return False
    qx = np.clip(x, boxes_xy[:, 0], boxes_xy[:, 2])
    qy = np.clip(y, boxes_xy[:, 1], boxes_xy[:, 3])
    return bool(((qx - x) ** 2 + (qy - y) ** 2 < radius_m**2).any())


def collision_rects(scene: Scene, robot_height_m: float) -> np.ndarray:
    """(N, 4) xy rectangles of every box the robot body (z in [0, height]) can hit."""
    b = scene.solid_boxes()
    keep = (b[:, 2] < robot_height_m) & (b[:, 5] > 0.0)
    return np.ascontiguousarray(b[keep][:, [0, 1, 3, 4]])


def is_navigable(
    scene: Scene, x: float, y: float, robot_radius_m: float, robot_height_m: float = 1.5
) -> bool:
    """Can the footprint disc stand at (x, y): inside the building and touching no solid box."""
    if scene.room_at(x, y) == 0 and not any(
        d.rect_m[0] <= x <= d.rect_m[2] and d.rect_m[1] <= y <= d.rect_m[3] for d in scene.doors
    ):
        return False
    return not footprint_collides(collision_rects(scene, robot_height_m), x, y, robot_radius_m)


def is_visible(
    scene: Scene,
    instance_id: int,
    T_world_camera: np.ndarray,
    intrinsics,
    min_pixels: int = 1,
    min_range_m: float = 0.0,
    max_range_m: float = 10.0,
    caster=None,
) -> bool:
    """Does object ``instance_id`` cover at least ``min_pixels`` valid pixels from this pose.

    Exact for the camera model: it renders the instance image with the scene ray caster.
    """
    from scanbot_sim_bridge.core.raycast import RayCaster

    caster = caster or RayCaster(scene)
    _, ids = caster.render(
        np.asarray(T_world_camera)[None], intrinsics, min_range_m=min_range_m,
        max_range_m=max_range_m,
    )  # fmt: skip
    return int((ids[0] == instance_id).sum()) >= min_pixels


# ------------------------------------------------------------------ surfaces


@dataclass(frozen=True)
class SurfaceMesh:
    """Visible scene surface. ``vertices`` (T, 3, 3) float64 metres per triangle, ``normals``
    (T, 3) outward unit normals, ``instance`` (T,) int32 (0 = wall/floor), ``kind`` (T,) uint8
    (0 floor, 1 wall, 2 object)."""

    vertices: np.ndarray
    normals: np.ndarray
    instance: np.ndarray
    kind: np.ndarray

    @property
    def areas(self) -> np.ndarray:
        v = self.vertices
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    @property
    def area_m2(self) -> float:
        return float(self.areas.sum())


KIND_FLOOR, KIND_WALL, KIND_OBJECT = 0, 1, 2


def _visible_face_rects(boxes: np.ndarray, inside_fn, structural: np.ndarray, ceiling_m: float):
    """Split each box face at the boundaries of boxes touching it; keep the pieces that are not
    covered by another box and (for structure) face the building interior.

    Yields (axis, sign, c, (p0, p1), (q0, q1), box_index) with the face plane ``x_axis = c``.
    """
    eps = 1e-6
    n = len(boxes)
    lo, hi = boxes[:, :3], boxes[:, 3:]
    for i in range(n):
        for axis in range(3):
            p_ax, q_ax = [a for a in range(3) if a != axis]
            for sign in (-1, 1):
                c = hi[i, axis] if sign > 0 else lo[i, axis]
                if axis == 2 and sign < 0 and c <= eps:
                    continue  # resting on the floor
                if axis == 2 and sign > 0 and c >= ceiling_m - eps:
                    continue  # against the ceiling
                fp = (lo[i, p_ax], hi[i, p_ax])
                fq = (lo[i, q_ax], hi[i, q_ax])
                # boxes that occupy the space just outside this face and overlap it
                probe = c + sign * 1e-4
                touch = (
                    (lo[:, axis] < probe)
                    & (hi[:, axis] > probe)
                    & (lo[:, p_ax] < fp[1] - eps)
                    & (hi[:, p_ax] > fp[0] + eps)
                    & (lo[:, q_ax] < fq[1] - eps)
                    & (hi[:, q_ax] > fq[0] + eps)
                )
                touch[i] = False
                js = np.nonzero(touch)[0]
                ps = {fp[0], fp[1]}
                qs = {fq[0], fq[1]}
                for j in js:
                    for v in (lo[j, p_ax], hi[j, p_ax]):
                        if fp[0] < v < fp[1]:
                            ps.add(v)
                    for v in (lo[j, q_ax], hi[j, q_ax]):
                        if fq[0] < v < fq[1]:
                            qs.add(v)
                ps, qs = sorted(ps), sorted(qs)
                for a in range(len(ps) - 1):
                    pm = 0.5 * (ps[a] + ps[a + 1])
                    for b in range(len(qs) - 1):
                        qm = 0.5 * (qs[b] + qs[b + 1])
                        covered = False
                        for j in js:
                            if lo[j, p_ax] < pm < hi[j, p_ax] and lo[j, q_ax] < qm < hi[j, q_ax]:
                                covered = True
                                break
                        if covered:
                            continue
                        if structural[i] and axis != 2:
                            pt = [0.0, 0.0, 0.0]
                            pt[axis], pt[p_ax], pt[q_ax] = probe + sign * 0.01, pm, qm
                            if not inside_fn(pt[0], pt[1]):
                                continue
                        yield axis, sign, c, (ps[a], ps[a + 1]), (qs[b], qs[b + 1]), i


def _rect_triangles(axis, sign, c, pr, qr):
    p_ax, q_ax = [a for a in range(3) if a != axis]
    corners = []
    for p, q in ((pr[0], qr[0]), (pr[1], qr[0]), (pr[1], qr[1]), (pr[0], qr[1])):
        v = [0.0, 0.0, 0.0]
        v[axis], v[p_ax], v[q_ax] = c, p, q
        corners.append(v)
    a, b, cc, d = (np.asarray(x) for x in corners)
    t1, t2 = np.stack([a, b, cc]), np.stack([a, cc, d])
    normal = np.zeros(3)
    normal[axis] = sign
    # orient counter-clockwise about the outward normal
    if np.dot(np.cross(b - a, cc - a), normal) < 0:
        t1, t2 = t1[[0, 2, 1]], t2[[0, 2, 1]]
    return [t1, t2], normal


def _floor_rects(scene: Scene, resolution_m: float) -> list[tuple[float, float, float, float]]:
    """Visible floor as row runs of 5 cm cells: interior minus floor-touching parts."""
    origin, h, w = grid_geometry(scene, resolution_m)
    inside = interior_mask(scene, resolution_m)
    cover = np.zeros_like(inside)
    b = scene.solid_boxes()
    on_floor = b[b[:, 2] <= 1e-6]
    _fill(cover, [(x[0], x[1], x[3], x[4]) for x in on_floor], origin, resolution_m)
    floor = inside & ~cover
    rects = []
    for r in range(h):
        row = floor[r]
        if not row.any():
            continue
        d = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
        starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
        y0 = origin[1] + r * resolution_m
        for s, e in zip(starts, ends):
            x0 = origin[0] + s * resolution_m
            rects.append((x0, y0, origin[0] + e * resolution_m, y0 + resolution_m))
    return rects


def surface_mesh(scene: Scene, floor_resolution_m: float = GT_RESOLUTION_M) -> SurfaceMesh:
    """Triangles of the visible surface: interior wall faces, floor, object faces.

    Box faces are split where other boxes touch them and covered pieces dropped (exact for
    axis-aligned boxes); exterior wall faces and faces on the floor or the ceiling are dropped; the
    floor is quantised to ``floor_resolution_m``. The ceiling is not part of the GT surface.
    """
    if "surface_mesh" in scene._cache:
        return scene._cache["surface_mesh"]
    boxes = scene.solid_boxes()
    ids = scene.solid_instance_ids()
    structural = ids == 0
    inside = interior_mask(scene, floor_resolution_m)
    origin, _, _ = grid_geometry(scene, floor_resolution_m)

    def inside_fn(x, y):
        r = int(math.floor((y - origin[1]) / floor_resolution_m))
        c = int(math.floor((x - origin[0]) / floor_resolution_m))
        return 0 <= r < inside.shape[0] and 0 <= c < inside.shape[1] and bool(inside[r, c])

    tris, normals, inst, kind = [], [], [], []
    for axis, sign, c, pr, qr, i in _visible_face_rects(
        boxes, inside_fn, structural, scene.wall_height_m
    ):
        t, nrm = _rect_triangles(axis, sign, c, pr, qr)
        tris += t
        normals += [nrm, nrm]
        inst += [ids[i]] * 2
        kind += [KIND_WALL if structural[i] else KIND_OBJECT] * 2
    for x0, y0, x1, y1 in _floor_rects(scene, floor_resolution_m):
        t, nrm = _rect_triangles(2, 1, 0.0, (x0, x1), (y0, y1))
        tris += t
        normals += [nrm, nrm]
        inst += [0, 0]
        kind += [KIND_FLOOR] * 2
    mesh = SurfaceMesh(
        np.asarray(tris, np.float64).reshape(-1, 3, 3),
        np.asarray(normals, np.float64).reshape(-1, 3),
        np.asarray(inst, np.int32),
        np.asarray(kind, np.uint8),
    )
    scene._cache["surface_mesh"] = mesh
    return mesh


@dataclass(frozen=True)
class SurfaceSamples:
    """Area-weighted surface samples: ``points`` (N, 3) float32 metres, ``normals`` (N, 3)
    float32, ``weights_m2`` (N,) float64 summing to the mesh area, ``instance`` (N,) int32,
    ``kind`` (N,) uint8 (0 floor, 1 wall, 2 object)."""

    points: np.ndarray
    normals: np.ndarray
    weights_m2: np.ndarray
    instance: np.ndarray
    kind: np.ndarray


def surface_samples(
    scene: Scene, density_per_m2: float = 400.0, seed: int = 0, mesh: SurfaceMesh | None = None
) -> SurfaceSamples:
    """Uniform random samples on every triangle, ⌈area·density⌉ per triangle (≥ 1); each
    sample's weight is its triangle's area / count, so the weights sum to the surface area."""
    if not (math.isfinite(density_per_m2) and density_per_m2 > 0):
        raise ValueError(f"density_per_m2: must be positive, got {density_per_m2}")
    mesh = mesh or surface_mesh(scene)
    areas = mesh.areas
    counts = np.maximum(1, np.ceil(areas * density_per_m2).astype(np.int64))
    tri = np.repeat(np.arange(len(areas)), counts)
    rng = np.random.default_rng(seed)
    r1, r2 = rng.random(len(tri)), rng.random(len(tri))
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    v = mesh.vertices[tri]
    pts = v[:, 0] + r1[:, None] * (v[:, 1] - v[:, 0]) + r2[:, None] * (v[:, 2] - v[:, 0])
    return SurfaceSamples(
        pts.astype(np.float32),
        mesh.normals[tri].astype(np.float32),
        (areas / counts)[tri],
        mesh.instance[tri],
        mesh.kind[tri],
    )


@dataclass(frozen=True)
class ObjectVoxels:
    """Per-object surface voxels: ``centers`` (N, 3) float32 metres (voxel centres on the
    ``voxel_size_m`` lattice anchored at the origin), ``normals`` (N, 3) float32 unit outward
    normals (mean of the faces in the voxel), ``instance`` (N,) int32."""

    centers: np.ndarray
    normals: np.ndarray
    instance: np.ndarray
    voxel_size_m: float

    def of(self, instance_id: int) -> tuple[np.ndarray, np.ndarray]:
        m = self.instance == instance_id
        return self.centers[m], self.normals[m]


def object_face_points(
    scene: Scene, step_m: float = VOXEL_SIZE_M / 2.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on every visible object face on a grid of about ``step_m``: (N, 3) float64
    points, (N, 3) outward normals, (N,) int64 instance ids."""
    mesh = surface_mesh(scene)
    sel = mesh.kind == KIND_OBJECT
    verts, nrms, inst = mesh.vertices[sel], mesh.normals[sel], mesh.instance[sel]
    pts_all, n_all, id_all = [], [], []
    # triangles come in pairs forming a rectangle: sample the rectangle grid once per pair
    for k in range(0, len(verts), 2):
        t = verts[k]
        lo, hi = (
            np.minimum(verts[k].min(0), verts[k + 1].min(0)),
            np.maximum(verts[k].max(0), verts[k + 1].max(0)),
        )
        axis = int(np.argmax(np.abs(nrms[k])))
        axes = [a for a in range(3) if a != axis]
        g = []
        for a in axes:
            n = max(1, int(math.ceil((hi[a] - lo[a]) / step_m)))
            g.append(lo[a] + (np.arange(n) + 0.5) * (hi[a] - lo[a]) / n)
        pp, qq = np.meshgrid(g[0], g[1], indexing="ij")
        p = np.empty((pp.size, 3))
        p[:, axis] = t[0, axis]
        p[:, axes[0]], p[:, axes[1]] = pp.ravel(), qq.ravel()
        pts_all.append(p)
        n_all.append(np.repeat(nrms[k][None], len(p), 0))
        id_all.append(np.full(len(p), inst[k], np.int64))
    if not pts_all:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.concatenate(pts_all), np.concatenate(n_all), np.concatenate(id_all)


def object_voxels(scene: Scene, voxel_size_m: float = VOXEL_SIZE_M) -> ObjectVoxels:
    """Voxelise every object's visible faces: face points at ½ voxel spacing → voxel keys.

    A face point is keyed by the voxel just inside the surface
    (:mod:`scanbot_common.core.voxel_keys`), exactly as the object map keys an observation."""
    if not (math.isfinite(voxel_size_m) and voxel_size_m > 0):
        raise ValueError(f"voxel_size_m: must be positive, got {voxel_size_m}")
    pts, nr, ids = object_face_points(scene, voxel_size_m / 2.0)
    if len(pts) == 0:
        z = np.zeros((0, 3), np.float32)
        return ObjectVoxels(z, z.copy(), np.zeros(0, np.int32), voxel_size_m)
    keys = surface_voxel_index(inset_along_normal(pts, nr), voxel_size_m)
    # one int64 per (instance, voxel): 16 bits id, 3 × 15 bits lattice index (±327 m)
    off = 1 << 14
    packed = (
        (ids << 45) | ((keys[:, 0] + off) << 30) | ((keys[:, 1] + off) << 15) | (keys[:, 2] + off)
    )
    uniq, inv = np.unique(packed, return_inverse=True)
    nsum = np.zeros((len(uniq), 3))
    for a in range(3):
        nsum[:, a] = np.bincount(inv, weights=nr[:, a], minlength=len(uniq))
    norm = np.linalg.norm(nsum, axis=1, keepdims=True)
    nsum = nsum / np.maximum(norm, 1e-12)
    lattice = np.stack([(uniq >> 30) & 0x7FFF, (uniq >> 15) & 0x7FFF, uniq & 0x7FFF], axis=1) - off
    centers = (lattice + 0.5) * voxel_size_m
    inst = (uniq >> 45).astype(np.int32)
    return ObjectVoxels(
        centers.astype(np.float32),
        nsum.astype(np.float32),
        inst,
        voxel_size_m,
    )


@dataclass(frozen=True)
class ObservabilityModel:
    """What a camera on the robot can see at all: a level camera at ``camera_height_m`` with
    vertical field of view ``vfov_deg``, over every reachable robot position (on a lattice of
    ``lattice_m``), within [``min_range_m``, ``max_range_m``] (the object map's valid range)
    and below ``max_incidence_deg`` of incidence."""

    camera_height_m: float = 1.25
    vfov_deg: float = 90.0
    min_range_m: float = 0.1
    max_range_m: float = 3.0
    max_incidence_deg: float = 85.0
    robot_radius_m: float = 0.3
    lattice_m: float = 0.25

    def __post_init__(self):
        for n in ("camera_height_m", "vfov_deg", "max_range_m", "robot_radius_m", "lattice_m"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{n}: must be > 0, got {v}")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError("need 0 ≤ min_range_m < max_range_m")
        if not 0 < self.max_incidence_deg <= 90:
            raise ValueError(
                f"max_incidence_deg: must be in (0, 90], got {self.max_incidence_deg}"
            )


def observable_object_voxels(
    scene: Scene, voxels: ObjectVoxels, model: ObservabilityModel | None = None
) -> np.ndarray:
    """(N,) bool per GT object voxel: observable from some reachable camera position (see
    :class:`ObservabilityModel`). Voxels below or above the camera's vertical field of view
    from every reachable position, out of range, or hidden from all of them are not: the OC
    denominator leaves them out (the paper counts visible voxels)."""
    from scanbot_sim_bridge.core.raycast import RayCaster, observable_points

    model = model or ObservabilityModel()
    reach = reachable_grid(scene, model.robot_radius_m)
    # robot positions on a coarse lattice: a lattice cell counts if it holds a reachable cell
    k = max(1, int(round(model.lattice_m / reach.resolution_m)))
    h, w = reach.data.shape
    free = reach.data == FREE
    free = np.pad(free, ((0, (-h) % k), (0, (-w) % k)))
    lat = free.reshape(free.shape[0] // k, k, free.shape[1] // k, k).any(axis=(1, 3))
    # the lattice cell's centre stands for the position; use the reachable cell nearest to it
    # would be exact, the centre is within half a lattice cell (0.125 m) of one
    return observable_points(
        RayCaster(scene), voxels.centers.astype(np.float64),
        voxels.normals.astype(np.float64), lat, reach.origin_xy_m, reach.resolution_m * k,
        model.camera_height_m, math.radians(model.vfov_deg), model.min_range_m,
        model.max_range_m, math.radians(model.max_incidence_deg),
        lift_m=0.5 * math.sqrt(3.0) * voxels.voxel_size_m + 1e-3,
    )  # fmt: skip
