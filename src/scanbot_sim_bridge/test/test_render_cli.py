"""sim_render writes a scene file, a top-down PNG and camera frames a person can look at."""

import numpy as np
from PIL import Image

from scanbot_sim_bridge.core.example_scenes import two_rooms
from scanbot_sim_bridge.core.scene import Scene
from scanbot_sim_bridge.render_cli import main


def test_render_generated_scene(tmp_path):
    out = tmp_path / "r"
    rc = main(["--split", "small", "--seed", "1", "--out", str(out), "--frames", "2",
               "--width", "48", "--height", "36"])  # fmt: skip
    assert rc == 0
    top = np.asarray(Image.open(out / "top_down.png"))
    assert top.ndim == 3 and top.shape[0] > 200 and top.std() > 10, "a non-blank picture"
    for k in range(2):
        assert (out / f"frame_{k:02d}.png").stat().st_size > 1000
    assert Scene.load(out / "scene.json").seed == 1


def test_render_scene_file_and_bad_input(tmp_path, capsys):
    path = two_rooms().save(tmp_path / "two.json")
    assert main(["--scene", str(path), "--out", str(tmp_path / "o"), "--frames", "0"]) == 0
    assert (tmp_path / "o" / "top_down.png").exists()
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "scanbot-scene", "format_version": 1}')
    assert main(["--scene", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "wall_height_m" in capsys.readouterr().err
