"""Incremental D* Lite (Koenig & Likhachev 2002, optimized version, Fig. 4) on the grid graph.

The search runs backwards from the goal, so ``g[v]`` estimates the cost from v to the goal and
the robot (the start) can move without invalidating anything: the key modifier ``k_m`` absorbs
the heuristic's drift. Cells may change cost in either direction; only the vertices whose edges
changed are re-evaluated, and ComputeShortestPath repairs just the part of the search the new
costs affect. Kernels are numba-compiled over typed numpy arrays with the indexed binary heap of
:mod:`.heap`; :class:`DStarLite` holds the state.

An unreachable goal (or one in an obstacle) empties the queue — every vertex is expanded a
bounded number of times — and is reported as ``unreachable`` together with the reachable cell
nearest the goal (a flood fill, O(H·W)). A safety cap on expansions turns any bug into a
``budget`` status, never a hang.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from scanbot_navigation.core.grid_graph import (
    INF,
    INF_I,
    SCALE,
    PaddedGrid,
    edge_costs,
    nearest_reachable,
    octile,
    offsets,
)
from scanbot_navigation.core.heap import (
    heap_clear,
    heap_pop_top,
    heap_push,
    heap_remove,
    heap_remove_unordered,
    heap_set_unordered,
    heapify,
    key_less,
    new_heap,
)

OK, UNREACHABLE, BUDGET = "ok", "unreachable", "budget"


@njit(cache=True, inline="always")
def _update_vertex(g, rhs, K, node, pos, size, u, start, km, ROW, COL):
    if g[u] != rhs[u]:
        m = min(g[u], rhs[u])
        heap_push(K, node, pos, size, u, m + octile(u, start, ROW, COL) + km, m)
    elif pos[u] >= 0:
        heap_remove(K, node, pos, size, u)


@njit(cache=True, inline="always")
def _best_rhs(pen, g, u, Wp):
    c = edge_costs(pen, u, Wp)
    off = offsets(Wp)
    best = INF_I
    for k in range(8):
        if c[k] < INF_I:
            t = c[k] + g[u + off[k]]
            if t < best:
                best = t
    return best


@njit(cache=True)
def compute_shortest_path(pen, g, rhs, K, node, pos, size, Wp, ROW, COL, start, goal, km,
                          max_exp):  # fmt: skip
    """ComputeShortestPath of the optimized D* Lite. Returns (expansions, finished)."""
    off = offsets(Wp)
    expansions = 0
    while size[0] > 0:
        u = node[0]
        a1 = K[0]
        a2 = K[1]
        ms = min(g[start], rhs[start])
        if not (key_less(a1, a2, ms + km, ms) or rhs[start] > g[start]):
            break
        if expansions >= max_exp:
            return expansions, False
        expansions += 1
        m = min(g[u], rhs[u])
        n1 = m + octile(u, start, ROW, COL) + km
        if key_less(a1, a2, n1, m):
            heap_push(K, node, pos, size, u, n1, m)
        elif g[u] > rhs[u]:
            g[u] = rhs[u]
            heap_pop_top(K, node, pos, size)  # u is the top
            gu = g[u]
            c = edge_costs(pen, u, Wp)  # symmetric graph: c(s, u) = c(u, s)
            for k in range(8):
                if c[k] < INF_I:
                    s = u + off[k]
                    if s != goal and c[k] + gu < rhs[s]:
                        rhs[s] = c[k] + gu
                        _update_vertex(g, rhs, K, node, pos, size, s, start, km, ROW, COL)
        else:
            g_old = g[u]
            g[u] = INF_I
            _update_vertex(g, rhs, K, node, pos, size, u, start, km, ROW, COL)
            c = edge_costs(pen, u, Wp)
            for k in range(8):
                if c[k] < INF_I:
                    s = u + off[k]
                    if s != goal and rhs[s] == c[k] + g_old:  # rhs[s] was supported by u
                        rhs[s] = _best_rhs(pen, g, s, Wp)
                        _update_vertex(g, rhs, K, node, pos, size, s, start, km, ROW, COL)
    return expansions, True


@njit(cache=True)
def update_cells(pen, g, rhs, K, node, pos, size, Wp, ROW, COL, start, goal, km, idx, vals,
                 mark):  # fmt: skip
    """Set ``pen[idx] = vals`` and re-evaluate every vertex with a changed outgoing edge.

    A cell's penalty enters the edges incident to it and the diagonals it is the corner of, so
    the vertices to update are the changed cells and their 8 neighbours. ``mark`` is scratch
    (bool, all False on entry and on return). Returns the number of vertices updated.
    """
    for i in range(len(idx)):
        pen[idx[i]] = vals[i]
    off = offsets(Wp)
    touched = np.empty(9 * len(idx), np.int64)
    n = 0
    for i in range(len(idx)):
        x = idx[i]
        for k in range(-1, 8):
            v = x if k < 0 else x + off[k]
            if not mark[v]:
                mark[v] = True
                touched[n] = v
                n += 1
    # A big batch re-keys the heap unordered and heapifies once (O(heap)), a small one sifts.
    batch = n > size[0] // 4
    for i in range(n):
        v = touched[i]
        mark[v] = False
        if v != goal:
            rhs[v] = _best_rhs(pen, g, v, Wp)
        if not batch:
            _update_vertex(g, rhs, K, node, pos, size, v, start, km, ROW, COL)
        elif g[v] != rhs[v]:
            m = min(g[v], rhs[v])
            heap_set_unordered(K, node, pos, size, v, m + octile(v, start, ROW, COL) + km, m)
        else:
            heap_remove_unordered(K, node, pos, size, v)
    if batch:
        heapify(K, node, pos, size)
    return n


@njit(cache=True)
def extract_path(pen, g, Wp, ROW, COL, start, goal, out):
    """Greedy descent on c(u, v) + g(v) from start; ties go nearer the goal. Returns length."""
    u = start
    out[0] = u
    n = 1
    gr = ROW[goal]
    gc = COL[goal]
    off = offsets(Wp)
    while u != goal:
        best = INF_I
        bv = -1
        bd = 0
        c = edge_costs(pen, u, Wp)
        for k in range(8):
            if c[k] < INF_I:
                v = u + off[k]
                t = c[k] + g[v]
                d = (ROW[v] - gr) ** 2 + (COL[v] - gc) ** 2
                if t < best or (t == best and d < bd):
                    best = t
                    bv = v
                    bd = d
        if bv < 0 or best >= INF_I or n >= len(out):
            return 0
        u = bv
        out[n] = u
        n += 1
    return n


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one (re)plan.

    status: 'ok', 'unreachable' or 'budget' (expansion cap hit: a bug guard).
    path: (M, 2) int64 (row, col) from start to goal; empty unless 'ok'.
    cost: path cost in cells (octile units × (1 + penalty)); inf unless 'ok'. The search itself
    runs on exact integers (:data:`grid_graph.SCALE` units per cell).
    nearest: (row, col) of the cell reachable from start nearest the goal, when 'unreachable'.
    expansions: vertices expanded by this call; updated: vertices re-evaluated since last plan.
    """

    status: str
    path: np.ndarray
    cost: float
    nearest: tuple[int, int] | None
    expansions: int
    updated: int


class DStarLite:
    """D* Lite state for one grid. ``pen``: (H, W) float64 penalties (copied; inf = blocked)."""

    def __init__(self, pen: np.ndarray, max_expansions_per_cell: float = 8.0):
        self.grid = PaddedGrid(pen)
        self.H, self.W = self.grid.H, self.grid.W
        n = len(self.grid.pen)
        self.pen = self.grid.pen
        self.g = np.full(n, INF_I, np.int64)  # integer units (grid_graph.SCALE per cell)
        self.rhs = np.full(n, INF_I, np.int64)
        self.heap = new_heap(n)
        self._mark = np.zeros(n, np.bool_)
        self._path_buf = np.empty(n, np.int64)
        self.max_expansions = int(max_expansions_per_cell * n) + 1000
        self.km = np.int64(0)
        self.goal = -1
        self.start = -1
        self._last = -1
        self._updated = 0

    @property
    def penalties(self) -> np.ndarray:
        """(H, W) view of the planner's current penalties."""
        return self.grid.penalties

    def _args(self):
        gr = self.grid
        return (self.pen, self.g, self.rhs, *self.heap, gr.Wp, gr.ROW, gr.COL)

    # ---------------------------------------------------------------- the D* Lite interface
    def set_goal(self, goal_rc, start_rc) -> None:
        """Start a new search towards ``goal_rc`` (a clean restart: all g and rhs cleared)."""
        self.goal = self.grid.vertex(goal_rc, "goal")
        self.start = self._last = self.grid.vertex(start_rc, "start")
        self.g.fill(INF_I)
        self.rhs.fill(INF_I)
        K, node, pos, size = self.heap
        heap_clear(pos, node, size)
        self.km = np.int64(0)
        self.rhs[self.goal] = 0
        h = octile(self.goal, self.start, self.grid.ROW, self.grid.COL)
        heap_push(K, node, pos, size, self.goal, h, np.int64(0))
        self._updated = 0

    def set_start(self, start_rc) -> None:
        """The robot moved: plan from ``start_rc`` next (k_m is updated lazily in plan())."""
        self.start = self.grid.vertex(start_rc, "start")

    def update_cells(self, rows, cols, values) -> int:
        """Change the penalty of cells (rows, cols) to ``values``; returns vertices updated."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        cols = np.asarray(cols, np.int64).reshape(-1)
        vals = np.asarray(values, np.float64).reshape(-1)
        if not (len(rows) == len(cols) == len(vals)):
            raise ValueError("update_cells: rows, cols and values differ in length")
        if len(rows) == 0:
            return 0
        if rows.min() < 0 or rows.max() >= self.H or cols.min() < 0 or cols.max() >= self.W:
            raise ValueError("update_cells: a cell lies outside the grid")
        if np.isnan(vals).any() or (vals < 0).any():
            raise ValueError("update_cells: penalties must be ≥ 0 or inf")
        idx = self.grid.vertices(rows, cols)
        if self.goal < 0:  # no search yet: just store the costs
            self.pen[idx] = vals
            return 0
        self._catch_up_start()
        n = update_cells(*self._args(), self.start, self.goal, self.km, idx, vals, self._mark)
        self._updated += int(n)
        return int(n)

    def update_penalties(self, pen: np.ndarray) -> int:
        """Replace all penalties by ``pen`` ((H, W)); only the cells that differ are updated."""
        pen = np.asarray(pen, np.float64)
        if pen.shape != (self.H, self.W):
            raise ValueError(f"pen: shape {pen.shape} ≠ planner grid {(self.H, self.W)}")
        rows, cols = np.nonzero(pen != self.penalties)
        return self.update_cells(rows, cols, pen[rows, cols])

    def _catch_up_start(self) -> None:
        # k_m += h(s_last, s_start) before keys are computed for the new start (paper, Fig. 4).
        if self.start != self._last:
            self.km += octile(self._last, self.start, self.grid.ROW, self.grid.COL)
            self._last = self.start

    def plan(self) -> PlanResult:
        """Repair the search for the current start, costs and goal; extract the path."""
        if self.goal < 0:
            raise RuntimeError("plan: no goal set (call set_goal first)")
        self._catch_up_start()
        gr = self.grid
        expansions, finished = compute_shortest_path(
            *self._args(), self.start, self.goal, self.km, self.max_expansions
        )
        updated, self._updated = self._updated, 0
        empty = np.zeros((0, 2), np.int64)
        if not finished:
            return PlanResult(BUDGET, empty, INF, None, int(expansions), updated)
        best = int(min(self.g[self.start], self.rhs[self.start]))
        cost = best / SCALE if best < INF_I else INF
        if self.start == self.goal and self.pen[self.goal] < INF:
            cost = 0.0
        n = 0
        if cost < INF:
            n = extract_path(self.pen, self.g, gr.Wp, gr.ROW, gr.COL, self.start, self.goal,
                             self._path_buf)  # fmt: skip
        if n == 0:
            near = int(nearest_reachable(self.pen, gr.Wp, gr.ROW, gr.COL, self.start, self.goal))
            nearest = tuple(int(x) for x in gr.cells(near)[0]) if near >= 0 else None
            return PlanResult(UNREACHABLE, empty, INF, nearest, int(expansions), updated)
        return PlanResult(OK, gr.cells(self._path_buf[:n]), cost, None, int(expansions), updated)

    def cost_to_goal(self, rc) -> float:
        """Current estimate of the cost from cell ``rc`` to the goal (cells; inf if unknown)."""
        v = self.grid.vertex(rc)
        best = int(min(self.g[v], self.rhs[v]))
        return best / SCALE if best < INF_I else INF
