"""No tool destroys data (issue 13): outputs that are inputs, existing outputs, failures half-way.

The rule lives in :mod:`activeclass_ros.files.outputs`; ``view --rrd``, ``bag recover -o`` and the
recorder apply it.  Each CLI case below is one of the issue's defects.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from activeclass_ros.bag import BagWriter, read_bag
from activeclass_ros.cli import main
from activeclass_ros.files.outputs import OutputError, check_output, safe_output
from bag_helpers import OBS_TOPIC, write_bag

BAGS = Path(__file__).resolve().parents[1] / "bags"


def files_in(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def test_view_refuses_to_write_its_recording_over_the_bag(tmp_path, capsys):
    """Issue: `activeclass view run.mcap --rrd run.mcap` exited 0 and replaced the bag."""
    bag = tmp_path / "run.mcap"
    write_bag(bag, 5)
    before = files_in(tmp_path)
    (tmp_path / "link.rrd").symlink_to(bag)
    for target in (bag, tmp_path / "link.rrd", tmp_path / "sub" / ".." / "run.mcap"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        assert main(["view", str(bag), "--rrd", str(target), "--force"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "would destroy the input" in err
    assert {k: v for k, v in files_in(tmp_path).items() if k != "link.rrd"} == before


def test_view_refuses_an_existing_recording_and_a_failure_changes_nothing(tmp_path, capsys):
    """Issue: a failing `view --rrd out.rrd` left an empty recording over an existing file."""
    no_observations = tmp_path / "empty.mcap"
    write_bag(no_observations, 0)
    out = tmp_path / "out.rrd"
    out.write_bytes(b"last week's recording")
    assert main(["view", str(no_observations), "--rrd", str(out)]) == 2
    assert "exists; give --force" in capsys.readouterr().err
    assert main(["view", str(no_observations), "--rrd", str(out), "--force"]) == 2  # fails while converting
    assert "has no messages" in capsys.readouterr().err
    assert out.read_bytes() == b"last week's recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.mcap", "out.rrd"]  # no temporary left


def test_recover_refuses_to_replace_another_bag_unless_forced(tmp_path, capsys):
    """Issue: `bag recover a.mcap -o b.mcap` silently replaced another bag."""
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_bag(a, 10, close=False)
    write_bag(b, 3)
    other = b.read_bytes()
    assert main(["bag", "recover", str(a), "-o", str(b)]) == 2
    assert "b.mcap: exists; give --force" in capsys.readouterr().err
    assert b.read_bytes() == other
    assert main(["bag", "recover", str(a), "-o", str(a), "--force"]) == 2  # never the input, even forced
    assert main(["bag", "recover", str(a), "-o", str(b), "--force"]) == 0
    assert sum(read_bag(b).topic_counts().values()) >= 5 and read_bag(b).complete


def test_safe_output_renames_on_success_and_removes_on_failure(tmp_path):
    target = tmp_path / "result.txt"
    with safe_output(target) as temporary:
        assert temporary.parent == tmp_path and temporary != target
        temporary.write_text("new")
        assert not target.exists()  # nothing in place until the block succeeds
    assert target.read_text() == "new"
    with pytest.raises(RuntimeError):
        with safe_output(target, force=True) as temporary:
            temporary.write_text("half")
            raise RuntimeError("disk full")
    assert target.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["result.txt"]
    with pytest.raises(OutputError, match="exists; give --force"):
        check_output(target)
    with pytest.raises(OutputError, match="does not exist"):
        check_output(tmp_path / "missing" / "x.rrd")


def test_a_directory_output_replaces_a_bag_directory_only(tmp_path):
    bag_dir = tmp_path / "run"
    with safe_output(bag_dir, directory=True) as temporary:
        with BagWriter(temporary / "run_0.mcap") as writer:
            writer.add_topic(OBS_TOPIC, "activeclass_msgs/msg/TargetObservation")
    assert [p.name for p in bag_dir.iterdir()] == ["run_0.mcap"]
    with safe_output(bag_dir, directory=True, force=True) as temporary:
        shutil.copy(bag_dir / "run_0.mcap", temporary / "run_0.mcap")
    assert [p.name for p in bag_dir.iterdir()] == ["run_0.mcap"]
    (bag_dir / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="not a bag; not replacing it"):
        check_output(bag_dir, force=True)
    with pytest.raises(OutputError, match="holds\\) the input"):
        check_output(tmp_path, inputs=[bag_dir / "run_0.mcap"], force=True)


def test_notes_go_to_stderr(tmp_path, capsys):
    """Issue: "note:" lines went to stdout, mixed with what a script reads."""
    killed = tmp_path / "killed.mcap"
    write_bag(killed, 20, close=False)
    assert main(["view", str(killed), "--rrd", str(tmp_path / "killed.rrd")]) == 0
    captured = capsys.readouterr()
    assert "note:" not in captured.out and "killed.rrd: " in captured.out
    assert captured.err.startswith(f"note: {killed}: truncated: killed.mcap bytes")


# One test per command that writes a file (docs/recording.md, "Outputs are never destroyed");
# evaluate --out and experiment: test_scaleout.py; the recorder: test_recorder.py.
def test_export_refuses_an_existing_file_and_its_input(tmp_path, capsys):
    """Issue 23: `export intruder --out config/models/medical.yaml` replaced the shipped model, exit 0."""
    model = tmp_path / "medical.yaml"
    model.write_text("# the shipped model\n")
    assert main(["export", "intruder", "--out", str(model)]) == 2
    assert "medical.yaml: exists; give --force" in capsys.readouterr().err
    assert model.read_text() == "# the shipped model\n"
    assert main(["export", "intruder", "--out", str(model), "--force"]) == 0
    capsys.readouterr()
    assert "intruder" in model.read_text()
    assert main(["export", str(model), "--out", str(model), "--force"]) == 2  # never the model it reads
    assert "would destroy the input" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["medical.yaml"]  # no temporary left


@pytest.mark.parametrize("option", ["--record", "--rerun"])
def test_demo_refuses_an_existing_recording_before_any_node_starts(tmp_path, capsys, option):
    out = tmp_path / ("run.mcap" if option == "--record" else "live.rrd")
    out.write_bytes(b"yesterday's run")
    assert main(["demo", "--scenario", "medical", "--episodes", "1", option, str(out)]) == 2
    assert "exists; give --force" in capsys.readouterr().err
    assert out.read_bytes() == b"yesterday's run" and [p.name for p in tmp_path.iterdir()] == [out.name]


def test_view_refuses_an_existing_screenshot(tmp_path, capsys):
    shot = tmp_path / "view.png"
    shot.write_bytes(b"a picture")
    assert main(["view", str(BAGS / "medical.mcap"), "--rrd", str(tmp_path / "v.rrd"), "--screenshot", str(shot)]) == 2
    assert "view.png: exists; give --force" in capsys.readouterr().err
    assert shot.read_bytes() == b"a picture" and [p.name for p in tmp_path.iterdir()] == ["view.png"]
