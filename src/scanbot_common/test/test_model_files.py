"""Training-log rows: a resumed run whose rows gained columns keeps every value in its column."""

import csv

from scanbot_common.core.model_files import append_row


def test_log_rows_keep_their_columns_when_a_resumed_run_adds_some(tmp_path):
    p = tmp_path / "log.csv"
    append_row(p, {"iteration": 0, "val_auc": 0.5})
    append_row(p, {"iteration": 1, "val_auc": 0.6})
    # a newer version resumes the run and logs one more column (in the middle of the row)
    append_row(p, {"iteration": 2, "val_dist_rel": -0.1, "val_auc": 0.7})
    # and an older row shape again (the new column left empty)
    append_row(p, {"iteration": 3, "val_auc": 0.8})
    rows = list(csv.DictReader(p.open()))
    assert [r["iteration"] for r in rows] == ["0", "1", "2", "3"]
    assert [r["val_auc"] for r in rows] == ["0.5", "0.6", "0.7", "0.8"]
    assert [r["val_dist_rel"] for r in rows] == ["", "", "-0.1", ""]
    assert not (tmp_path / "log.tmp").exists()


def test_bool_options_parse_false_as_false():
    """argparse's type=bool read "--flag false" as True (any non-empty string); the config
    parser reads true/false, 1/0, yes/no and refuses anything else."""
    import dataclasses

    import pytest

    from scanbot_common.core.model_files import config_from_argv

    @dataclasses.dataclass(frozen=True)
    class Cfg:
        flag: bool = False
        n: int = 1

    assert config_from_argv(Cfg, [], "p", "d") == Cfg(False, 1)
    assert config_from_argv(Cfg, ["--flag", "false"], "p", "d").flag is False
    assert config_from_argv(Cfg, ["--flag", "0"], "p", "d").flag is False
    assert config_from_argv(Cfg, ["--flag", "true", "--n", "3"], "p", "d") == Cfg(True, 3)
    with pytest.raises(SystemExit):
        config_from_argv(Cfg, ["--flag", "maybe"], "p", "d")
