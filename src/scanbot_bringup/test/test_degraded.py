"""The degraded-sensing table's command: each condition reaches the simulator, a short scan per
cell, resumable output, the table's shares against the undegraded run."""

import json

import pytest

from scanbot_bringup.degraded import CONDITIONS, episode_config, main, table


def test_each_condition_changes_only_its_own_noise_fields():
    base = episode_config("small", 100000, "realistic", "gt", 60.0).world.noise
    for name, change in CONDITIONS.items():
        noise = episode_config("small", 100000, name, "gt", 60.0).world.noise
        for field, value in change.items():
            assert getattr(noise, field) == pytest.approx(value)
        others = {k: v for k, v in vars(noise).items() if k not in change}
        assert others == {k: v for k, v in vars(base).items() if k not in change}
    with pytest.raises(ValueError, match="condition"):
        episode_config("small", 100000, "fog", "gt", 60.0)


def test_a_short_run_writes_rows_and_the_table(tmp_path, capsys):
    args = ["--out", str(tmp_path), "--seeds", "100001", "--conditions",
            "realistic,camera_freeze", "--poses", "gt", "--budget-m", "3"]  # fmt: skip
    assert main(args) == 0
    rows = [json.loads(f.read_text()) for f in sorted(tmp_path.glob("*.json"))]
    assert {r["condition"] for r in rows} == {"realistic", "camera_freeze"}
    assert all(r["distance_m"] <= 4.0 and r["frames"] > 0 for r in rows)
    text = (tmp_path / "table.md").read_text()
    assert "| realistic | gt | 1 |" in text and "1.00×" in text
    assert main(args) == 0  # resumed: nothing is run again
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--seeds", "5"])  # a training seed


def test_table_counts_endings_and_frozen_frames():
    row = {"condition": "camera_freeze", "pose": "gt", "split": "small", "seed": 1,
           "termination": "budget", "sc": 0.4, "mc": 0.5, "oc": 0.2, "distance_m": 60.0,
           "frames": 100, "degraded_frames": 0, "frozen_frames": 20, "slip_bursts": 0,
           "position_rmse_m": 0.0}  # fmt: skip
    ref = dict(row, condition="realistic", sc=0.8, oc=0.4, frozen_frames=0)
    text = table([ref, row])
    line = next(x for x in text.splitlines() if x.startswith("| camera_freeze"))
    assert "0.50×" in line and "budget 1" in line and "| 20 |" in line
