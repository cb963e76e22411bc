"""The 8-connected grid graph every search uses: octile edge costs from per-cell penalties.

Cell penalties (:mod:`.costmap`) are 0 free, > 0 costlier, ``inf`` blocked. The edge between
8-neighbours u and v costs

    step(u, v) · (1 + (pen[u] + pen[v]) / 2),   step = 1 (orthogonal) or √2 (diagonal),

in cells, and is absent (inf) when either end is blocked, or — for a diagonal — when either of
the two cells it passes between is blocked (no corner cutting). The graph is symmetric and every
edge costs at least its octile length, so the octile distance is an admissible and consistent
heuristic.

Kernels work on a *padded* copy: an (H+2)×(W+2) grid, flattened, with a blocked border, so a
neighbour is ``u + dr·Wp + dc`` with no bounds test and no integer division in the inner loops
(vertex v = (row + 1)·Wp + col + 1). ``ROW``/``COL`` give a vertex's padded row and column.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT2 = math.sqrt(2.0)
INF = np.inf
#: Searches run on exact integer costs: 1 cell = SCALE units. Float keys made ties depend on
#: rounding, and a one-ulp difference hid an inconsistent vertex behind the heap top, ending a
#: replan with a wrong cost (found by the 720×720 benchmark's A* cross-check). With integers,
#: ties are exact and D* Lite is correct as proved. Rounding one edge moves its cost by at most
#: 0.5 / 2^32 ≈ 1.2e-10 cells.
SCALE = 2**32
STEP = np.int64(SCALE)  # orthogonal step
DIAG = np.int64(round(SQRT2 * SCALE))  # diagonal step (STEP ≤ DIAG ≤ 2·STEP: octile is consistent)
#: "No path" in integer units; sums with it (plus k_m and h) stay far below 2^63.
INF_I = np.int64(2**62)


class PaddedGrid:
    """Index helpers for an (H, W) grid stored padded. ``pen``: (Hp·Wp,) float64."""

    def __init__(self, pen2d: np.ndarray):
        pen2d = np.asarray(pen2d, np.float64)
        if pen2d.ndim != 2 or 0 in pen2d.shape:
            raise ValueError(f"pen: expected a non-empty (H, W) array, got shape {pen2d.shape}")
        if np.isnan(pen2d).any() or (pen2d < 0).any():
            raise ValueError("pen: penalties must be ≥ 0 or inf, got NaN or negative values")
        self.H, self.W = pen2d.shape
        self.Hp, self.Wp = self.H + 2, self.W + 2
        full = np.full((self.Hp, self.Wp), INF)
        full[1:-1, 1:-1] = pen2d
        self.pen = full.reshape(-1)
        r, c = np.divmod(np.arange(self.Hp * self.Wp, dtype=np.int64), self.Wp)
        self.ROW = r.astype(np.int32)
        self.COL = c.astype(np.int32)

    @property
    def penalties(self) -> np.ndarray:
        """(H, W) view of the unpadded penalties."""
        return self.pen.reshape(self.Hp, self.Wp)[1:-1, 1:-1]

    def vertex(self, rc, name: str = "cell") -> int:
        r, c = int(rc[0]), int(rc[1])
        if not (0 <= r < self.H and 0 <= c < self.W):
            raise ValueError(f"{name}: cell {(r, c)} outside the {self.H}×{self.W} grid")
        return (r + 1) * self.Wp + c + 1

    def vertices(self, rows, cols) -> np.ndarray:
        return (np.asarray(rows, np.int64) + 1) * self.Wp + np.asarray(cols, np.int64) + 1

    def cells(self, v) -> np.ndarray:
        """Vertices → (N, 2) int64 (row, col) of the unpadded grid."""
        v = np.asarray(v, np.int64).reshape(-1)
        return np.stack([v // self.Wp - 1, v % self.Wp - 1], axis=1)


@njit(cache=True, inline="always")
def octile(a, b, ROW, COL):
    """Octile distance between vertices a and b, in integer units (int64)."""
    dr = np.int64(abs(ROW[a] - ROW[b]))
    dc = np.int64(abs(COL[a] - COL[b]))
    if dr > dc:
        return dc * DIAG + (dr - dc) * STEP
    return dr * DIAG + (dc - dr) * STEP


@njit(cache=True, inline="always")
def offsets(Wp):
    """Vertex offsets of the 8 neighbours: NW, N, NE, W, E, SW, S, SE."""
    return (-Wp - 1, -Wp, -Wp + 1, -1, 1, Wp - 1, Wp, Wp + 1)


@njit(cache=True, inline="always")
def _cost(step, pu, pv):
    # round half up; symmetric in (pu, pv), and ≥ step because the factor is ≥ 1
    return np.int64(step * (1.0 + 0.5 * (pu + pv)) + 0.5)


@njit(cache=True, inline="always")
def edge_costs(pen, u, Wp):
    """Integer costs of the 8 edges out of u, in :func:`offsets` order (INF_I where absent).

    Unrolled on purpose: a loop over offset tables ran 6× slower under numba. Safe on border
    vertices: a blocked u returns before any neighbour is read.
    """
    pu = pen[u]
    if pu == INF:
        return (INF_I, INF_I, INF_I, INF_I, INF_I, INF_I, INF_I, INF_I)
    n = pen[u - Wp]
    e = pen[u + 1]
    s = pen[u + Wp]
    w = pen[u - 1]
    st = float(STEP)
    dg = float(DIAG)
    cn = _cost(st, pu, n) if n < INF else INF_I
    ce = _cost(st, pu, e) if e < INF else INF_I
    cs = _cost(st, pu, s) if s < INF else INF_I
    cw = _cost(st, pu, w) if w < INF else INF_I
    p = pen[u - Wp - 1]
    cnw = _cost(dg, pu, p) if (p < INF and n < INF and w < INF) else INF_I
    p = pen[u - Wp + 1]
    cne = _cost(dg, pu, p) if (p < INF and n < INF and e < INF) else INF_I
    p = pen[u + Wp - 1]
    csw = _cost(dg, pu, p) if (p < INF and s < INF and w < INF) else INF_I
    p = pen[u + Wp + 1]
    cse = _cost(dg, pu, p) if (p < INF and s < INF and e < INF) else INF_I
    return (cnw, cn, cne, cw, ce, csw, cs, cse)


@njit(cache=True)
def reachable_from(pen, Wp, start, out):
    """Mark in ``out`` (bool, cleared here) every vertex connected to ``start``; returns count."""
    out[:] = False
    if pen[start] == INF:
        return 0
    off = offsets(Wp)
    stack = np.empty(len(pen), np.int64)
    top = 1
    stack[0] = start
    out[start] = True
    count = 1
    while top > 0:
        top -= 1
        u = stack[top]
        c = edge_costs(pen, u, Wp)
        for k in range(8):
            if c[k] < INF_I:
                v = u + off[k]
                if not out[v]:
                    out[v] = True
                    stack[top] = v
                    top += 1
                    count += 1
    return count


@njit(cache=True)
def nearest_reachable(pen, Wp, ROW, COL, start, goal):
    """The vertex connected to ``start`` nearest (Euclidean) to ``goal``; −1 if start is blocked.

    O(H·W): a flood fill, then a scan. Ties go to the lower vertex number.
    """
    seen = np.zeros(len(pen), np.bool_)
    if reachable_from(pen, Wp, start, seen) == 0:
        return -1
    gr = ROW[goal]
    gc = COL[goal]
    best = -1
    best_d = INF
    for v in range(len(pen)):
        if seen[v]:
            d = (ROW[v] - gr) ** 2 + (COL[v] - gc) ** 2
            if d < best_d:
                best_d = d
                best = v
    return best


@njit(cache=True)
def path_cost(pen, Wp, path):
    """Sum of edge costs (cells) along ``path`` ((M,) int64 vertices); inf if a step is not an
    edge."""
    off = offsets(Wp)
    total = np.int64(0)
    for i in range(len(path) - 1):
        u = path[i]
        v = path[i + 1]
        c = edge_costs(pen, u, Wp)
        found = False
        for k in range(8):
            if u + off[k] == v:
                if c[k] == INF_I:
                    return INF
                total += c[k]
                found = True
                break
        if not found:
            return INF
    return total / SCALE


def grid_path_cost(pen2d: np.ndarray, path_rc: np.ndarray) -> float:
    """Cost of an (M, 2) (row, col) path on (H, W) penalties (inf if it is not a graph path)."""
    g = PaddedGrid(pen2d)
    path_rc = np.asarray(path_rc, np.int64).reshape(-1, 2)
    if len(path_rc) == 0:
        return INF
    if (path_rc < 0).any() or (path_rc[:, 0] >= g.H).any() or (path_rc[:, 1] >= g.W).any():
        return INF
    return float(path_cost(g.pen, g.Wp, g.vertices(path_rc[:, 0], path_rc[:, 1])))
