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
