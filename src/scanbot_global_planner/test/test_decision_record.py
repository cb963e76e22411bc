"""Decision records: what the global policy saw and answered, round-tripped and explained."""

import io

import numpy as np
import pytest

from scanbot_common.core.grid import GridMap
from scanbot_global_planner.core.decision_record import (
    explain,
    load_decision,
    main,
    record_name,
    save_decision,
)
from scanbot_global_planner.core.interface import GlobalObservation


def _obs(quality=True):
    occ = np.zeros((30, 50), np.int8)  # two walled rooms, each with an unknown patch
    occ[[0, -1], :] = occ[:, [0, -1]] = 100
    occ[:, 24:26] = 100  # the wall between them has a 0.3 m gap: too narrow to pass
    occ[14:17, 24:26] = 0
    occ[10:15, 8:13] = occ[10:15, 36:41] = -1
    q = np.arange(2 * 30 * 50, dtype=np.uint8).reshape(2, 30, 50) if quality else None
    return GlobalObservation(GridMap(occ, 0.1, (-1.0, 2.0), 0.0), (0.5, 3.5, 0.3), q,
                             ("a", "b") if quality else (), ((9.0, 9.0),))  # fmt: skip


def test_a_record_round_trips_the_observation_and_answer(tmp_path):
    obs = _obs()
    path = save_decision(tmp_path, 3, obs, {"success": True, "message": "{}"}, [(1.5, 2.5)])
    assert path.name == "0003.npz"
    back, answer, visited = load_decision(path)
    np.testing.assert_array_equal(back.occupancy.data, obs.occupancy.data)
    assert back.occupancy.resolution_m == 0.1 and back.occupancy.origin_xy_m == (-1.0, 2.0)
    assert back.pose_xy_yaw == obs.pose_xy_yaw and back.failed_goals_xy == ((9.0, 9.0),)
    np.testing.assert_array_equal(back.quality_map, obs.quality_map)
    assert back.channel_names == ("a", "b")
    assert answer == {"success": True, "message": "{}"} and visited == ((1.5, 2.5),)
    no_q, _, _ = load_decision(save_decision(tmp_path, 4, _obs(quality=False), {}))
    assert no_q.quality_map is None and no_q.channel_names == ()


def test_explain_separates_connected_and_fallback_frontiers(tmp_path):
    # the robot is left of the wall; the right half's frontiers are behind the narrow gap
    path = save_decision(tmp_path, 0, _obs(), {"success": False, "message": "no goal left"})
    out = io.StringIO()
    rep = explain(path, out=out)
    assert rep["frontiers_connected"] == 1 and rep["frontiers_unconnected"] == 2
    assert "unconnected (fallback)" in out.getvalue()


def test_bad_records_and_names_are_refused(tmp_path, capsys):
    bad = tmp_path / "x.npz"
    np.savez(bad, other=np.zeros(2))
    with pytest.raises(ValueError, match="not a decision record"):
        load_decision(bad)
    assert main(["explain", str(bad)]) == 2
    assert "not a decision record" in capsys.readouterr().err
    with pytest.raises(ValueError):
        record_name(-1)
    good = save_decision(tmp_path, 1, _obs(), {})
    assert main(["explain", str(good)]) == 0
