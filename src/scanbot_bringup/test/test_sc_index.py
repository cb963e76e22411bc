"""SC from the TSDF voxels equals SC from Open3D's surface extraction + a k-d tree."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from scanbot_bringup.core import metrics
from scanbot_bringup.core.episode import Episode, EpisodeConfig
from scanbot_bringup.core.sc_index import SurfaceCoverage


@pytest.mark.parametrize("sensor", ["ideal", "realistic"])
def test_voxel_path_equals_extraction_and_kdtree(sensor):
    ep = Episode(EpisodeConfig(split="small", seed=90_002, global_policy="frontier",
                               local_policy="none", sensor=sensor, max_distance_m=3.0))  # fmt: skip
    ep.run()
    g = ep.gt.samples
    cov = SurfaceCoverage(g.points, 0.1)
    d_new = cov.nearest(ep.tsdf)
    d_old, _ = cKDTree(ep.tsdf.surface_points()).query(g.points, distance_upper_bound=0.1)
    both = np.isfinite(d_old) & np.isfinite(d_new)
    assert np.array_equal(np.isfinite(d_old), np.isfinite(d_new))
    assert both.sum() > 1000
    np.testing.assert_allclose(d_new[both], d_old[both], atol=1e-5)
    new = cov.completeness(ep.tsdf, g.weights_m2, metrics.SC_EPSILONS_M)
    old = metrics.scene_completeness(g.points, g.weights_m2, ep.tsdf.surface_points())
    # Open3D computes the points in float32, the kernel in float64: a sample within ~1e-6 m of
    # an ε can fall on the other side (one sample's weight)
    assert new == pytest.approx(old, abs=2e-3)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="gt_points"):
        SurfaceCoverage(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="max_eps_m"):
        SurfaceCoverage(np.zeros((2, 3)), 0.0)
    cov = SurfaceCoverage(np.zeros((2, 3)), 0.05)

    class Empty:
        frames = 0

    assert np.isinf(cov.nearest(Empty())).all()
    with pytest.raises(ValueError, match="weights"):
        cov.completeness(Empty(), [1.0], (0.05,))
    with pytest.raises(ValueError, match="max_eps_m"):
        cov.completeness(Empty(), [1.0, 1.0], (0.1,))


@pytest.mark.parametrize("block_count", [30000, 400])  # 400: the block hashmap rehashes
def test_incremental_equals_a_full_pass_after_every_frame(block_count):
    """The kept distances, recomputed only near the blocks integrated since the last call,
    equal a full pass over every voxel after every frame — through turns, new rooms and a
    rehash of the block hashmap (which moves every block's buffer)."""
    ep = Episode(EpisodeConfig(split="small", seed=90_002, global_policy="frontier",
                               local_policy="none", sensor="realistic",
                               tsdf_block_count=block_count))  # fmt: skip
    g = ep.gt.samples
    inc, ref = SurfaceCoverage(g.points, 0.1), SurfaceCoverage(g.points, 0.1)
    ep.sense()
    calls = partial = 0
    for step in range(90):
        ep._drive(0.25 if step % 30 < 20 else 0.0, 0.0 if step % 30 < 20 else 0.8)
        if step % 3:
            continue
        frames = ep.tsdf.frames
        changed = len(ep.tsdf.blocks_changed_since(inc._cache[2])) if inc._cache else -1
        got, want = inc.nearest(ep.tsdf), ref.nearest(ep.tsdf, full=True)
        np.testing.assert_array_equal(got, want)
        calls += 1
        partial += 0 < changed < ep.tsdf.blocks_used
        assert ep.tsdf.frames == frames
    assert calls == 30 and partial >= 10, "the incremental path must have been taken"
    assert np.isfinite(want).sum() > 1000
    if block_count == 400:
        assert ep.tsdf.vbg.hashmap().capacity() > 400, "the hashmap was meant to rehash"


def test_blocks_changed_since_counts_frames():
    ep = Episode(EpisodeConfig(split="small", seed=90_002, global_policy="frontier",
                               local_policy="none", sensor="ideal"))  # fmt: skip
    assert len(ep.tsdf.blocks_changed_since(-1)) == 0  # nothing integrated
    ep.sense()
    everything = ep.tsdf.blocks_changed_since(-1)
    assert len(everything) == ep.tsdf.blocks_used > 0
    assert len(ep.tsdf.blocks_changed_since(ep.tsdf.frames)) == 0
    ep.sense()  # the same view again: every block it touches changes
    again = ep.tsdf.blocks_changed_since(1)
    assert 0 < len(again) <= ep.tsdf.blocks_used
