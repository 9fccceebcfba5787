"""The Ray driver's file upload while the learner rotates its step checkpoints."""

import os
from pathlib import Path

from aviary import ray_driver


def _learner_over(run: Path) -> ray_driver.LearnerActor:
    # Only the upload's state: the native learner is not needed to walk a directory.
    actor = ray_driver.LearnerActor.__new__(ray_driver.LearnerActor)
    actor.dir = run
    actor.seen = {}
    return actor


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_changed_files_uploads_new_and_changed_files_once_and_skips_local_ones(tmp_path):
    run = tmp_path / "run"
    _write(run / "config.json", "{}")
    _write(run / "student" / "step-00000010" / "model.bpk", "a")
    _write(run / "dataset" / "frames.bin", "big")
    _write(run / "student" / ".step-00000020.tmp-1" / "model.bpk", "partial")
    _write(run / "report.json.tmp", "partial")
    actor = _learner_over(run)
    first = dict(actor.changed_files())
    assert sorted(first) == ["config.json", "student/step-00000010/model.bpk"]
    assert actor.changed_files() == []
    _write(run / "student" / "step-00000010" / "model.bpk", "bb")
    assert [p for p, _ in actor.changed_files()] == ["student/step-00000010/model.bpk"]


def test_a_step_checkpoint_removed_during_the_walk_is_left_out(tmp_path, monkeypatch):
    # The failure CI met: the learner pruned step-N while the walk was below it.
    run = tmp_path / "run"
    _write(run / "student" / "step-00000150" / "model.bpk", "old")
    _write(run / "student" / "step-00000160" / "model.bpk", "new")
    _write(run / "student" / "step-00000160" / "config.json", "{}")
    real_walk = os.walk

    def pruning_walk(top, *args, **kwargs):
        for root, dirs, files in real_walk(top, *args, **kwargs):
            if Path(root).name == "step-00000160":
                # Listed, then gone before it is read.
                (Path(root) / "model.bpk").unlink()
            yield root, dirs, files
            if Path(root).name == "student":
                # Listed, then gone before the walk opens it.
                for f in (run / "student" / "step-00000150").iterdir():
                    f.unlink()
                (run / "student" / "step-00000150").rmdir()

    monkeypatch.setattr(ray_driver.os, "walk", pruning_walk)
    got = dict(_learner_over(run).changed_files())
    assert sorted(got) == ["student/step-00000160/config.json"]
