"""The indexed binary heap against a plain dictionary reference under random operations."""

import numpy as np

from scanbot_navigation.core.heap import heap_clear, heap_pop, heap_push, heap_remove, new_heap


def test_heap_matches_reference_under_random_push_update_remove_pop():
    rng = np.random.default_rng(3)
    n = 300
    K, node, pos, size = new_heap(n)
    ref: dict[int, tuple[float, float]] = {}
    for _ in range(20000):
        op = rng.random()
        v = int(rng.integers(n))
        if op < 0.5:
            key = (float(rng.integers(0, 50)), float(rng.integers(0, 5)))  # many ties
            heap_push(K, node, pos, size, v, *key)
            ref[v] = key
        elif op < 0.7:
            heap_remove(K, node, pos, size, v)
            ref.pop(v, None)
        else:
            u = heap_pop(K, node, pos, size)
            if not ref:
                assert u == -1
                continue
            best = min(ref.values())
            assert ref[u] == best, f"popped key {ref[u]}, smallest is {best}"
            del ref[u]
        assert size[0] == len(ref)
        for w, key in ref.items():
            i = pos[w]
            assert node[i] == w and (K[2 * i], K[2 * i + 1]) == key
    heap_clear(pos, node, size)
    assert size[0] == 0 and (pos == -1).all()
