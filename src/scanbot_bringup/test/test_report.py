"""The evaluation report: table rows (mean ± std) and curve plots from episode files."""

import json
import math

from scanbot_bringup.report import curve_on_grid, write_report


def _episode(seed, method, sc, mc, dist):
    curve = [
        {"distance_m": 0.0, "sc": {"0.025": 0.0, "0.05": 0.0, "0.1": 0.0}, "mc": 0.1, "oq": 0.0,
         "oc": 0.0, "time_s": 0.0},
        {"distance_m": dist, "sc": {"0.025": sc / 2, "0.05": sc, "0.1": sc}, "mc": mc, "oq": 0.2,
         "oc": 0.3, "time_s": dist * 4},
    ]  # fmt: skip
    return {
        "episode": f"small_{seed}_{method}_gt", "method": method, "termination": "budget_spent",
        "scene": {"split": "small", "seed": seed, "generator": "1.0.0"},
        "config": {"pose_mode": "gt", "max_distance_m": 20.0, "tsdf_voxel_m": 0.03,
                   "world": {"camera": {"width_px": 128, "height_px": 128, "hfov_deg": 90.0,
                                        "height_m": 1.25, "max_range_m": 10.0}}},
        "final": {**curve[-1], "rois": 3, "nbvs": 0},
        "curve": curve,
        "stats": {"rois": 3, "nbvs": 0, "replans": 5, "distance_to_threshold_m": dist if sc >= 0.7
                  else math.nan},
    }  # fmt: skip


def test_report_table_and_curves(tmp_path):
    (tmp_path / "episodes").mkdir()
    for seed, sc, mc, dist in ((1, 0.8, 0.9, 10.0), (2, 0.6, 0.7, 20.0)):
        (tmp_path / "episodes" / f"{seed}.json").write_text(
            json.dumps(_episode(seed, "frontier", sc, mc, dist))
        )
    (tmp_path / "run.json").write_text(json.dumps({"commands": ["scanbot evaluate x"],
                                                   "code": ["abc123"]}))  # fmt: skip
    text = write_report(tmp_path).read_text()
    row = next(line for line in text.splitlines() if line.startswith("| small | frontier"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[3] == "2"  # n
    assert cells[4] == "0.800 ± 0.100"  # MC
    assert cells[6] == "0.700 ± 0.100"  # SC@5
    assert cells[10] == "15.0 ± 5.0"  # distance
    assert cells[15] == "10.0 ± 0.0 (1/2)"  # time-to-threshold: only one episode reached it
    assert "(code abc123)" in text
    assert (tmp_path / "curves_small.png").stat().st_size > 0
    grid = [0.0, 5.0, 10.0, 25.0]
    ep = _episode(1, "frontier", 0.8, 0.9, 10.0)
    assert list(curve_on_grid(ep, "sc", grid)) == [0.0, 0.0, 0.8, 0.8]
