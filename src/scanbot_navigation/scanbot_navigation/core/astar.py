"""From-scratch A* on the same grid graph: the baseline D* Lite is benchmarked against.

Forward search, octile heuristic (admissible and consistent, so the first expansion of the goal
is optimal), the indexed binary heap of :mod:`.heap` keyed (f, −g): ties go to the deeper node,
the usual choice that keeps A* from flooding open areas (a strong baseline). numba-compiled
like D* Lite, so the comparison measures the algorithms, not the languages.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from scanbot_navigation.core.grid_graph import (
    INF,
    INF_I,
    SCALE,
    PaddedGrid,
    edge_costs,
    octile,
    offsets,
)
from scanbot_navigation.core.heap import heap_clear, heap_pop, heap_push, new_heap


@njit(cache=True)
def _astar(pen, Wp, ROW, COL, start, goal, g, parent, closed, K, node, pos, size):
    g[:] = INF_I
    closed[:] = False
    heap_clear(pos, node, size)
    if pen[start] == INF or pen[goal] == INF:
        return INF_I, 0
    g[start] = 0
    parent[start] = -1
    heap_push(K, node, pos, size, start, octile(start, goal, ROW, COL), np.int64(0))
    off = offsets(Wp)
    expansions = 0
    while size[0] > 0:
        u = heap_pop(K, node, pos, size)
        if u == goal:
            return g[u], expansions
        closed[u] = True
        expansions += 1
        c = edge_costs(pen, u, Wp)
        for k in range(8):
            if c[k] < INF_I:
                v = u + off[k]
                t = g[u] + c[k]
                if not closed[v] and t < g[v]:
                    g[v] = t
                    parent[v] = u
                    heap_push(K, node, pos, size, v, t + octile(v, goal, ROW, COL), -t)
    return INF_I, expansions


class AStar:
    """Reusable buffers for repeated from-scratch searches on (H, W) grids."""

    def __init__(self, H: int, W: int):
        self.grid = PaddedGrid(np.zeros((H, W)))
        n = len(self.grid.pen)
        self.g = np.empty(n, np.int64)
        self.parent = np.empty(n, np.int64)
        self.closed = np.empty(n, np.bool_)
        self.heap = new_heap(n)
        self.expansions = 0

    def plan(self, pen: np.ndarray, start_rc, goal_rc) -> tuple[float, np.ndarray]:
        """(cost in cells, (M, 2) (row, col) path); (inf, empty) if there is none.

        ``pen``: (H, W) penalties, copied into the padded buffer (part of "from scratch").
        """
        gr = self.grid
        gr.penalties[:] = pen
        s, t = gr.vertex(start_rc, "start"), gr.vertex(goal_rc, "goal")
        cost, self.expansions = _astar(gr.pen, gr.Wp, gr.ROW, gr.COL, s, t, self.g, self.parent,
                                       self.closed, *self.heap)  # fmt: skip
        if cost >= INF_I:
            return INF, np.zeros((0, 2), np.int64)
        v = [t]
        while v[-1] != s:
            v.append(int(self.parent[v[-1]]))
        return int(cost) / SCALE, gr.cells(v[::-1])
