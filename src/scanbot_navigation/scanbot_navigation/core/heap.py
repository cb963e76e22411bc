"""An indexed binary min-heap on numba typed arrays, keyed by exact (k1, k2) integer pairs.

Every vertex has at most one entry; ``pos[v]`` is its slot (−1 when absent), so a key can be
changed or an entry removed in O(log n) — the decrease-key D* Lite needs. The heap lives in
plain numpy arrays so numba-compiled searches use it without Python objects:

    K     : (2N,) int64    keys, interleaved: slot i holds (K[2i], K[2i+1]) = (k1, k2)
    node  : (N,) int32     vertex of each slot
    pos   : (N,) int32     slot of each vertex, −1 when the vertex is not queued
    size  : (1,) int64     number of entries

Interleaving the two keys puts a slot's comparison in one cache line (~30 % faster than two
separate key arrays on 25k-entry heaps).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def new_heap(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arrays for an empty heap over ``n`` vertices: (K, node, pos, size)."""
    return (
        np.zeros(2 * n, np.int64),
        np.zeros(n, np.int32),
        np.full(n, -1, np.int32),
        np.zeros(1, np.int64),
    )


@njit(cache=True, inline="always")
def key_less(a1, a2, b1, b2):
    return a1 < b1 or (a1 == b1 and a2 < b2)


@njit(cache=True)
def _sift_up(K, node, pos, i):
    v = node[i]
    a1 = K[2 * i]
    a2 = K[2 * i + 1]
    while i > 0:
        p = (i - 1) >> 1
        b1 = K[2 * p]
        b2 = K[2 * p + 1]
        if key_less(a1, a2, b1, b2):
            K[2 * i] = b1
            K[2 * i + 1] = b2
            w = node[p]
            node[i] = w
            pos[w] = i
            i = p
        else:
            break
    K[2 * i] = a1
    K[2 * i + 1] = a2
    node[i] = v
    pos[v] = i


@njit(cache=True)
def _sift_down(K, node, pos, n, i):
    v = node[i]
    a1 = K[2 * i]
    a2 = K[2 * i + 1]
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        b1 = K[2 * c]
        b2 = K[2 * c + 1]
        if c + 1 < n:
            r1 = K[2 * c + 2]
            r2 = K[2 * c + 3]
            if key_less(r1, r2, b1, b2):
                c += 1
                b1 = r1
                b2 = r2
        if key_less(b1, b2, a1, a2):
            K[2 * i] = b1
            K[2 * i + 1] = b2
            w = node[c]
            node[i] = w
            pos[w] = i
            i = c
        else:
            break
    K[2 * i] = a1
    K[2 * i + 1] = a2
    node[i] = v
    pos[v] = i


@njit(cache=True)
def heap_push(K, node, pos, size, v, a1, a2):
    """Insert vertex ``v`` with key (a1, a2), or change its key if it is queued."""
    i = pos[v]
    if i < 0:
        i = size[0]
        size[0] += 1
        K[2 * i] = a1
        K[2 * i + 1] = a2
        node[i] = v
        pos[v] = i
        _sift_up(K, node, pos, i)
    else:
        up = key_less(a1, a2, K[2 * i], K[2 * i + 1])
        K[2 * i] = a1
        K[2 * i + 1] = a2
        if up:
            _sift_up(K, node, pos, i)
        else:
            _sift_down(K, node, pos, size[0], i)


@njit(cache=True)
def heap_remove(K, node, pos, size, v):
    """Remove vertex ``v`` if queued."""
    i = pos[v]
    if i < 0:
        return
    pos[v] = -1
    last = size[0] - 1
    size[0] = last
    if i == last:
        return
    w = node[last]
    K[2 * i] = K[2 * last]
    K[2 * i + 1] = K[2 * last + 1]
    node[i] = w
    pos[w] = i
    _sift_up(K, node, pos, i)
    _sift_down(K, node, pos, last, pos[w])


@njit(cache=True)
def heap_pop(K, node, pos, size):
    """Remove and return the vertex with the smallest key (−1 when empty)."""
    if size[0] == 0:
        return -1
    v = node[0]
    heap_remove(K, node, pos, size, v)
    return v


@njit(cache=True)
def heap_clear(pos, node, size):
    for i in range(size[0]):
        pos[node[i]] = -1
    size[0] = 0


@njit(cache=True)
def heap_pop_top(K, node, pos, size):
    """Remove the top entry with a bottom-up sift: the hole goes down along the smaller
    children (one comparison per level), then the last entry rises from there. Cheaper than
    :func:`heap_remove` on the top, since the last entry usually belongs near the bottom."""
    if size[0] == 0:
        return -1
    v = node[0]
    pos[v] = -1
    n = size[0] - 1
    size[0] = n
    if n == 0:
        return v
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and key_less(K[2 * c + 2], K[2 * c + 3], K[2 * c], K[2 * c + 1]):
            c += 1
        K[2 * i] = K[2 * c]
        K[2 * i + 1] = K[2 * c + 1]
        w = node[c]
        node[i] = w
        pos[w] = i
        i = c
    w = node[n]
    K[2 * i] = K[2 * n]
    K[2 * i + 1] = K[2 * n + 1]
    node[i] = w
    pos[w] = i
    _sift_up(K, node, pos, i)
    return v


@njit(cache=True)
def heap_set_unordered(K, node, pos, size, v, a1, a2):
    """Insert or re-key ``v`` without restoring the heap order; call :func:`heapify` after a
    batch. Batches of many updates are O(n) this way instead of O(n log n)."""
    i = pos[v]
    if i < 0:
        i = size[0]
        size[0] += 1
        node[i] = v
        pos[v] = i
    K[2 * i] = a1
    K[2 * i + 1] = a2


@njit(cache=True)
def heap_remove_unordered(K, node, pos, size, v):
    """Remove ``v`` without restoring the heap order (see :func:`heap_set_unordered`)."""
    i = pos[v]
    if i < 0:
        return
    pos[v] = -1
    last = size[0] - 1
    size[0] = last
    if i != last:
        w = node[last]
        K[2 * i] = K[2 * last]
        K[2 * i + 1] = K[2 * last + 1]
        node[i] = w
        pos[w] = i


@njit(cache=True)
def heapify(K, node, pos, size):
    """Restore the heap order of all entries (Floyd, O(n))."""
    n = size[0]
    for i in range(n // 2 - 1, -1, -1):
        _sift_down(K, node, pos, n, i)
