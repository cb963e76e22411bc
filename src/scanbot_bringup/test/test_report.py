"""The evaluation report: table rows (mean ± std), paired comparison, curve plots, ``compare``."""

import json
import math

import numpy as np
import pytest

from scanbot_bringup.cli import main as cli_main
from scanbot_bringup.report import curve_on_grid, distance_grid, write_report


def _episode(seed, method, sc, mc, dist):
    """An episode in the older format (no sensor, AUC or decision times)."""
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


def _new_episode(seed, method, sensor, auc_sc, collisions=1, reached=12.0):
    """An episode in the new format: sensor, AUCs, decision times, observable share."""
    ep = _episode(seed, method, 0.8, 0.9, 20.0)
    ep["episode"] = f"small_{seed}_{method}_gt_{sensor}"
    ep["config"]["sensor"] = sensor
    ep["config"]["max_time_s"] = 600.0
    ep["curve"] = [
        {"distance_m": float(d), "time_s": 4.0 * d, "mc": 0.9 * d / 20, "oc": 0.3 * d / 20,
         "oq": 0.2 * d / 20, "sc": {"0.025": 0.4 * d / 20, "0.05": 0.8 * d / 20,
                                    "0.1": 0.8 * d / 20}}
        for d in range(21)
    ]  # fmt: skip
    ep["auc"] = {"sc_distance": auc_sc, "mc_distance": 0.5, "oc_distance": 0.2,
                 "oq_distance": 0.1, "sc_time": auc_sc / 2, "mc_time": 0.4, "oc_time": 0.1}  # fmt: skip
    ep["auc_budget"] = {"distance_m": 20.0, "time_s": 600.0}
    ep["stats"].update(collisions=collisions, global_decision_ms=[10.0, 20.0, 30.0],
                       local_decision_ms=[1.0, 3.0], observable_share=0.75,
                       distance_to_threshold_m=reached, time_to_threshold_s=None)  # fmt: skip
    return ep


def _write(run, eps):
    (run / "episodes").mkdir(parents=True, exist_ok=True)
    for e in eps:
        (run / "episodes" / f"{e['episode']}.json").write_text(json.dumps(e))


def _summary(text):
    """The summary table as {(split, method, pose, sensor): {column: cell}}."""
    lines = text.splitlines()
    i = next(i for i, line in enumerate(lines) if line.startswith("| split |"))
    hdr = [c.strip() for c in lines[i].strip("|").split("|")]
    rows = {}
    for line in lines[i + 2 :]:
        if not line.startswith("|"):
            break
        cells = dict(zip(hdr, (c.strip() for c in line.strip("|").split("|")), strict=True))
        rows[(cells["split"], cells["method"], cells["pose"], cells["sensor"])] = cells
    return rows


def _paired(text, title_start):
    """{metric label: {column: cell}} of the paired table whose title starts so."""
    lines = text.splitlines()
    i = next(i for i, line in enumerate(lines) if line.startswith("### " + title_start))
    hdr = [c.strip() for c in lines[i + 2].strip("|").split("|")]
    out = {}
    for line in lines[i + 4 :]:
        if not line.startswith("|"):
            break
        cells = dict(zip(hdr, (c.strip() for c in line.strip("|").split("|")), strict=True))
        out[cells["metric"]] = cells
    return out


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
    assert cells[3] == "ideal"  # older episodes: no sensor field → the ideal sensor
    assert cells[4] == "2"  # n
    assert cells[5] == "0.800 ± 0.100"  # MC
    assert cells[7] == "0.700 ± 0.100"  # SC@5
    cols = _summary(text)[("small", "frontier", "gt", "ideal")]
    assert cols["distance (m)"] == "15.0 ± 5.0"
    assert cols["to SC≥0.7 & MC≥0.6 (m)"] == "10.0 ± 0.0 (1/2)"  # only one episode reached it
    for c in ("AUC SC@5 (d)", "AUC MC (d)", "AUC OC (d)", "AUC SC@5 (t)", "collisions (total)",
              "global decision (ms)", "local decision (ms)", "observable share"):  # fmt: skip
        assert cols[c] == "–"  # older episodes lack these fields
    assert "(code abc123)" in text
    assert "## Paired comparison against frontier" in text
    assert "No other method" in text
    assert (tmp_path / "curves_small.png").stat().st_size > 0
    grid = [0.0, 5.0, 10.0, 25.0]
    ep = _episode(1, "frontier", 0.8, 0.9, 10.0)
    assert list(curve_on_grid(ep, "sc", grid)) == [0.0, 0.0, 0.8, 0.8]
    assert list(curve_on_grid(ep, "oc", grid)) == [0.0, 0.0, 0.3, 0.3]


def test_new_format_columns_and_paired_section(tmp_path):
    eps = []
    for seed, base_auc, delta in ((1, 0.40, 0.10), (2, 0.50, 0.05), (3, 0.45, 0.08),
                                  (4, 0.55, -0.02)):  # fmt: skip
        for sensor in ("ideal", "realistic"):
            eps.append(_new_episode(seed, "frontier", sensor, base_auc, collisions=seed))
            eps.append(_new_episode(seed, "frontier+greedy", sensor, base_auc + delta,
                                    collisions=0, reached=math.nan if seed == 4 else 8.0))  # fmt: skip
    _write(tmp_path, eps)
    text = write_report(tmp_path).read_text()
    rows = _summary(text)
    assert set(rows) == {("small", m, "gt", s) for m in ("frontier", "frontier+greedy")
                         for s in ("ideal", "realistic")}  # fmt: skip
    base = rows[("small", "frontier", "gt", "realistic")]
    t_auc = [0.40 / 2, 0.5 / 2, 0.45 / 2, 0.55 / 2]
    assert base["n"] == "4"
    assert base["AUC SC@5 (d)"] == f"{np.mean([0.40, 0.5, 0.45, 0.55]):.3f} ± " \
                                   f"{np.std([0.40, 0.5, 0.45, 0.55]):.3f}"  # fmt: skip
    assert base["AUC MC (d)"] == "0.500 ± 0.000"
    assert base["AUC OC (d)"] == "0.200 ± 0.000"
    assert base["AUC SC@5 (t)"] == f"{np.mean(t_auc):.3f} ± {np.std(t_auc):.3f}"
    assert base["collisions (total)"] == "2.5 (10)"
    assert base["global decision (ms)"] == "20.0"  # median over every decision
    assert base["local decision (ms)"] == "2.0"
    assert base["observable share"] == "0.750 ± 0.000"
    assert rows[("small", "frontier+greedy", "gt", "ideal")]["to SC≥0.7 & MC≥0.6 (m)"] == (
        "8.0 ± 0.0 (3/4)"
    )
    assert "How to read" in text and "excludes 0" in text
    for sensor in ("ideal", "realistic"):
        t = _paired(text, f"small · gt · {sensor}: frontier+greedy vs frontier")
        assert set(t) == {"AUC SC@5 (distance) ↑", "AUC MC (distance) ↑", "AUC OC (distance) ↑",
                          "final SC@5 ↑", "final OC ↑", "distance to SC≥0.7 & MC≥0.6 (m) ↓"}  # fmt: skip
        auc = t["AUC SC@5 (distance) ↑"]
        assert auc["n"] == "4"
        a = np.array([0.40, 0.50, 0.45, 0.55])
        b = a + [0.10, 0.05, 0.08, -0.02]
        assert auc["baseline"] == f"{a.mean():.3f}" and auc["method"] == f"{b.mean():.3f}"
        assert auc["Δ mean [95 % CI]"].startswith(f"{(b - a).mean():+.3f} [")
        assert auc["Δ %"] == "+11.1 %"
        assert auc["Wilcoxon p"] == "0.250"  # exact: 3 of 4 positive, ranks 4 + 2 + 3
        assert auc["P(improvement)"] == "0.75"
        mc = t["AUC MC (distance) ↑"]
        assert mc["Wilcoxon p"] == "1.000" and "all differences 0" in mc["note"]
        thr = t["distance to SC≥0.7 & MC≥0.6 (m) ↓"]
        # seed 4 never reached it: counted as the 20 m budget
        assert thr["method"] == f"{(8 * 3 + 20) / 4:.1f}" and "censored" in thr["note"]
        assert thr["P(improvement)"] == "0.75"
    # another baseline
    text = write_report(tmp_path, baseline="frontier+greedy").read_text()
    assert "## Paired comparison against frontier+greedy" in text
    t = _paired(text, "small · gt · ideal: frontier vs frontier+greedy")
    assert t["AUC SC@5 (distance) ↑"]["P(improvement)"] == "0.25"
    png = tmp_path / "curves_small.png"
    assert png.stat().st_size > 0


def test_distance_grid_resolves_a_metre():
    for budget in (20.0, 60.0, 400.0, 1234.5):
        g = distance_grid(budget)
        assert g[0] == 0.0 and g[-1] == budget and np.max(np.diff(g)) <= 1.0


def test_compare_command(tmp_path, capsys):
    base, learned = tmp_path / "base", tmp_path / "learned"
    _write(base, [_new_episode(s, "frontier", "ideal", 0.4 + 0.01 * s) for s in range(1, 6)])
    _write(learned, [_new_episode(s, "learned", "ideal", 0.5 + 0.01 * s) for s in range(1, 6)])
    out = tmp_path / "cmp.md"
    rc = cli_main(["compare", str(base), str(learned), "--baseline", "frontier", "--methods",
                   "learned", "--metrics", "auc_sc_distance,final_sc", "--out", str(out)])  # fmt: skip
    assert rc == 0
    printed = capsys.readouterr().out
    assert "### small · gt · ideal: learned vs frontier (5 scenes)" in printed
    assert out.read_text().strip() == printed.strip()
    t = _paired(printed, "small · gt · ideal: learned vs frontier")
    assert set(t) == {"AUC SC@5 (distance) ↑", "final SC@5 ↑"}
    assert t["AUC SC@5 (distance) ↑"]["Δ mean [95 % CI]"] == "+0.100 [+0.100, +0.100]"
    assert t["AUC SC@5 (distance) ↑"]["P(improvement)"] == "1.00"

    def fails(args, message):
        with pytest.raises(SystemExit) as exc:
            cli_main(["compare", *args])
        assert exc.value.code == 2
        assert message in capsys.readouterr().err

    fails([str(base), str(learned), "--methods", "nope"], "unknown method 'nope'")
    fails([str(base), "--baseline", "nope"], "unknown method 'nope'")
    fails([str(base), str(learned), "--metrics", "sc"], "unknown metric 'sc'")
    (tmp_path / "empty" / "episodes").mkdir(parents=True)
    fails([str(tmp_path / "empty")], "no episodes")
    fails([str(tmp_path / "missing")], "not a run directory")
    fails([str(base)], "nothing to compare")
    other = tmp_path / "other"
    _write(other, [_new_episode(s, "learned", "realistic", 0.5) for s in range(1, 3)])
    fails([str(base), str(other), "--methods", "learned"], "no common scenes")


def test_trajectory_plot_marks_roi_and_nbv_goals(tmp_path):
    from PIL import Image

    from scanbot_bringup.report import plot_trajectory
    from scanbot_sim_bridge.core.scene import generate_scene

    s = generate_scene("small", 3).start
    traj = [[s.x_m + 0.1 * i, s.y_m, s.yaw_rad] for i in range(20)]
    ep = {"episode": "t", "scene": {"split": "small", "seed": 3}, "config": {"pose_mode": "gt"},
          "trajectory_gt": traj, "trajectory_est": traj, "termination": "budget",
          "final": {"sc": {"0.05": 0.5}, "mc": 0.5, "distance_m": 2.0}}  # fmt: skip
    plot_trajectory(ep, tmp_path / "plain.png")
    ep["goals"] = {"roi": [[s.x_m + 1.0, s.y_m + 1.0], [s.x_m + 2.0, s.y_m]],
                   "nbv": [[s.x_m + 1.5, s.y_m + 0.5]]}  # fmt: skip
    plot_trajectory(ep, tmp_path / "goals.png")

    def magenta(p):
        a = np.asarray(Image.open(p).convert("RGB")).astype(int)
        return int(((a[..., 0] > 150) & (a[..., 1] < 80) & (a[..., 2] > 150)).sum())

    assert magenta(tmp_path / "plain.png") == 0
    assert magenta(tmp_path / "goals.png") > 30
