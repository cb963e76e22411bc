"""Save-service files: fixed names in the run directory, never through a symlink, atomic."""

import os

import pytest
from hypothesis import given
from hypothesis import strategies as st

from scanbot_common.core.safe_files import check_file_name, output_file


def test_writes_atomically_into_the_directory(tmp_path):
    with output_file(tmp_path / "run", "objects.json") as tmp:
        assert tmp.parent == tmp_path / "run" and tmp.name != "objects.json"
        tmp.write_text("{}")
        assert not (tmp_path / "run" / "objects.json").exists(), "not visible before the end"
    assert (tmp_path / "run" / "objects.json").read_text() == "{}"
    assert os.listdir(tmp_path / "run") == ["objects.json"], "no temporary left"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    (tmp_path / "m.ply").write_text("old")
    with pytest.raises(RuntimeError), output_file(tmp_path, "m.ply") as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer crashed")
    assert (tmp_path / "m.ply").read_text() == "old" and os.listdir(tmp_path) == ["m.ply"]


def test_a_planted_symlink_is_refused_and_its_target_untouched(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    run = tmp_path / "run"
    run.mkdir()
    (run / "trajectory.csv").symlink_to(victim)
    with pytest.raises(ValueError, match="symlink"), output_file(run, "trajectory.csv") as tmp:
        tmp.write_text("overwritten")
    assert victim.read_text() == "precious"
    linked = tmp_path / "linked_run"
    linked.symlink_to(run)
    with pytest.raises(ValueError, match="symlink"), output_file(linked, "a.json"):
        pass


@pytest.mark.parametrize("name", ["../x.json", "/etc/passwd", "a/b.json", "..", ".", "",
                                  "a\\b", "x\x00.json"])  # fmt: skip
def test_names_that_leave_the_directory_are_refused(tmp_path, name):
    with pytest.raises(ValueError), output_file(tmp_path, name):
        pass
    assert os.listdir(tmp_path) == []


@given(st.text(min_size=1, max_size=40))
def test_any_accepted_name_stays_in_the_directory(name):
    try:
        check_file_name(name)
    except ValueError:
        return
    assert "/" not in name and name not in (".", "..") and not os.path.isabs(name)
