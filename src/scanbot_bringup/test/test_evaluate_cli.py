"""``scanbot evaluate`` arguments: scene files and their splits, sensors, seeds, frontier tuning."""

import json

import pytest

from scanbot_bringup import evaluate
from scanbot_sim_bridge.core.scene import SPLITS, generate_scene


def test_split_of_area_follows_the_paper_ranges_and_splits_the_gaps():
    for name, (lo, hi) in SPLITS.items():
        assert evaluate.split_of_area(lo) == name and evaluate.split_of_area(hi) == name
    assert evaluate.split_of_area(98.0) == "small" and evaluate.split_of_area(99.0) == "medium"
    assert evaluate.split_of_area(250.0) == "large" and evaluate.split_of_area(5000.0) == "xlarge"
    for bad in (0.0, -3.0, float("nan")):
        with pytest.raises(ValueError):
            evaluate.split_of_area(bad)


def test_scene_files_from_a_directory_or_a_glob(tmp_path):
    with pytest.raises(ValueError, match="no scene file"):
        evaluate.scene_files(str(tmp_path))
    for i in (2, 1):
        (tmp_path / f"plan{i}.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("x")
    assert [f.name for f in evaluate.scene_files(str(tmp_path))] == ["plan1.json", "plan2.json"]
    assert [f.name for f in evaluate.scene_files(str(tmp_path / "plan2*"))] == ["plan2.json"]


def test_episode_ids_name_the_sensor():
    assert evaluate.episode_id("small", 100000, "frontier+greedy", "gt", "realistic") == (
        "small_100000_frontier-greedy_gt_realistic"
    )


def test_bad_arguments_are_refused(tmp_path, capsys):
    def refused(*argv):
        with pytest.raises(SystemExit) as e:
            evaluate.main([*argv, "--out", str(tmp_path / "run")])
        assert e.value.code == 2
        return capsys.readouterr().err

    assert "sensor" in refused("--sensors", "lidar")
    assert "validation seed" in refused("--seeds", "90000")
    assert "train seed" in refused("--seeds", "5")
    assert "fields:" in refused("--frontier", '{"no_such": 1}', "--allow-training-seeds")
    assert "must be" in refused("--frontier", '{"gain_scale": -1}', "--allow-training-seeds")
    assert "no scene file" in refused("--scene-files", str(tmp_path / "none*.json"))


def test_an_episode_on_a_user_scene_file_reports_its_file_split(tmp_path):
    # a generated medium house saved as a user's floor plan: its split comes from its area
    scene = generate_scene("medium", 90_010)
    (tmp_path / "plans").mkdir()
    (tmp_path / "plans" / "my_house.json").write_text(scene.to_json())
    out = tmp_path / "run"
    rc = evaluate.main(["--scene-files", str(tmp_path / "plans"), "--methods", "frontier",
                        "--budget-m", "2", "--workers", "1", "--sensors", "ideal",
                        "--frontier", '{"potential_scale": 2.0}', "--out", str(out)])  # fmt: skip
    assert rc == 0
    ep = json.loads((out / "episodes" / "medium_my_house_frontier_gt_ideal.json").read_text())
    assert ep["scene"]["split"] == "medium" and ep["scene"]["seed"] == "my_house"
    assert ep["config"]["frontier"]["potential_scale"] == 2.0
    assert ep["config"]["sensor"] == "ideal"
    assert set(ep["auc"]) >= {"sc_distance", "mc_distance", "oc_distance", "sc_time"}
    d = [c["distance_m"] for c in ep["curve"]]
    assert max(b - a for a, b in zip(d, d[1:], strict=False)) <= 1.0 + 0.3  # one control step
    assert 0.0 < ep["stats"]["observable_share"] <= 1.0
    assert len(ep["stats"]["global_decision_ms"]) >= 1
    meta = json.loads((out / "run.json").read_text())
    assert meta["sensors"]["ideal"]["depth_sigma_base_m"] == 0.0
    assert (out / "results.md").read_text().count("medium") >= 1
