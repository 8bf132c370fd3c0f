"""locate: what a PATH names; a convert output that produced no episode is a valid, empty output."""

from __future__ import annotations

from pathlib import Path

import pytest

from tactile_data.cli import main
from tactile_data.locate import Located, NotAnEpisodePath, locate
from tactile_data.manifest import STATE_DIR
from tactile_data.validate import validate


@pytest.fixture
def empty_out(tmp_path) -> Path:
    """What a convert whose every trial failed (or that was stopped before the first episode) leaves."""
    out = tmp_path / "out"
    (out / STATE_DIR).mkdir(parents=True)
    (out / STATE_DIR / "lock").write_text("12345\n")
    (out / "episodes").mkdir()
    return out


def test_a_convert_output_without_episodes_is_an_empty_output(empty_out):
    assert locate(empty_out) == Located(empty_out, (), None)
    assert locate(empty_out / "episodes") == Located(empty_out / "episodes", (), None)
    assert validate(locate(empty_out)) == []


def test_an_empty_output_still_reports_its_problems(empty_out):
    (empty_out / STATE_DIR / "trial_000.json").write_text("{")  # a power cut mid-write
    assert validate(locate(empty_out)) == [f"{STATE_DIR}/trial_000.json: unreadable or malformed manifest "
                                           "(run convert again)"]


@pytest.mark.parametrize("make", ["missing", "plain folder", "empty episodes folder", "other file"])
def test_what_is_no_output_and_holds_no_episodes_is_refused(tmp_path, make):
    path = tmp_path / "x"
    if make == "plain folder":
        path.mkdir()
    elif make == "empty episodes folder":
        path = tmp_path / "episodes"
        path.mkdir()
    elif make == "other file":
        path = tmp_path / "x.json"
        path.write_text("{}")
    with pytest.raises(NotAnEpisodePath, match=rf"^{path}: "):
        locate(path)


def test_the_cli_on_an_empty_output(empty_out, capsys):
    assert main(["validate", str(empty_out), "--quiet"]) == 0
    assert capsys.readouterr().out == "0 MCAP file(s): valid\n"
    assert main(["info", str(empty_out), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("0 episodes") and not captured.err
    assert main(["annotate", str(empty_out), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("annotated 0 episode(s)") and not captured.err
