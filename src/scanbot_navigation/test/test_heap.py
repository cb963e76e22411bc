"""The indexed binary heap against a plain dictionary reference under random operations."""

import numpy as np

from scanbot_navigation.core.heap import (
    heap_clear,
    heap_pop,
    heap_pop_top,
    heap_push,
    heap_remove,
    heap_remove_unordered,
    heap_set_unordered,
    heapify,
    new_heap,
)


def test_heap_matches_reference_under_random_push_update_remove_pop():
    rng = np.random.default_rng(3)
    n = 300
    K, node, pos, size = new_heap(n)
    ref: dict[int, tuple[float, float]] = {}
    for _ in range(20000):
        op = rng.random()
        v = int(rng.integers(n))
        if op < 0.5:
            key = (int(rng.integers(0, 50)), int(rng.integers(0, 5)))  # many ties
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


def test_pop_top_and_unordered_batches_keep_the_heap_valid():
    rng = np.random.default_rng(4)
    n = 500
    K, node, pos, size = new_heap(n)
    ref: dict[int, tuple[float, float]] = {}
    for _ in range(300):
        if rng.random() < 0.3:  # a batch of unordered updates, then one heapify
            for _ in range(int(rng.integers(1, 80))):
                v = int(rng.integers(n))
                if rng.random() < 0.8:
                    key = (int(rng.integers(0, 40)), int(rng.integers(0, 4)))
                    heap_set_unordered(K, node, pos, size, v, *key)
                    ref[v] = key
                else:
                    heap_remove_unordered(K, node, pos, size, v)
                    ref.pop(v, None)
            heapify(K, node, pos, size)
        for _ in range(int(rng.integers(0, 10))):
            u = heap_pop_top(K, node, pos, size)
            if not ref:
                assert u == -1
                break
            assert ref[u] == min(ref.values())
            del ref[u]
        assert size[0] == len(ref)
        for i in range(1, size[0]):  # the heap property itself
            p = (i - 1) // 2
            assert (K[2 * p], K[2 * p + 1]) <= (K[2 * i], K[2 * i + 1])
        for w, key in ref.items():
            assert node[pos[w]] == w and (K[2 * pos[w]], K[2 * pos[w] + 1]) == key
