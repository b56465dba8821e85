"""Verified checkpoints (ninet.train.manifest): sizes and sha256 in a manifest, fallback on damage, exact resume."""

from __future__ import annotations

import hashlib
import json

import pytest
import torch

from ninet.checkpoint import read_metadata, read_tensors
from ninet.errors import CheckpointError, ConfigError
from ninet.train import TrainConfig, Trainer
from ninet.train.manifest import MANIFEST, CheckpointStore
from ninet.train.run_dir import LAST, STATE
from tests.train.test_trainer import tiny


class Notes:
    """Training events that keep the notes (fallback lines) and ignore the rest."""

    def __init__(self, notes: list[str]):
        self.notes = notes

    def started(self, info): ...
    def advanced(self, step): ...
    def stepped(self, row): ...
    def validated(self, row): ...

    def note(self, text: str) -> None:
        self.notes.append(text)


def _write(text: str):
    return lambda path: path.write_bytes(text.encode())


def _store(tmp_path, steps=(1, 2, 3)) -> CheckpointStore:
    store = CheckpointStore(tmp_path)
    for step in steps:
        store.commit(step, _write(f"weights {step}"), _write(f"state {step}"))
    return store


def test_manifest_names_the_newest_two_with_sizes_and_sha256(tmp_path):
    _store(tmp_path)
    manifest = json.loads((tmp_path / MANIFEST).read_text())
    assert [e["step"] for e in manifest["checkpoints"]] == [3, 2]
    for entry in manifest["checkpoints"]:
        for role, text in (("weights", "weights"), ("state", "state")):
            record, body = entry["files"][role], f"{text} {entry['step']}".encode()
            assert record["size"] == len(body) and record["sha256"] == hashlib.sha256(body).hexdigest()
            assert (tmp_path / record["file"]).read_bytes() == body
    # step 1 is no longer named: its files are gone; last.* are step 3's bytes
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == [
        "step-00000002.safetensors", "step-00000002.train.safetensors",
        "step-00000003.safetensors", "step-00000003.train.safetensors"]  # fmt: skip
    assert (tmp_path / LAST).read_bytes() == b"weights 3" and (tmp_path / STATE).read_bytes() == b"state 3"


def _flip(path, at=3):
    data = bytearray(path.read_bytes())
    data[at] ^= 0x10
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["bit-flip", "truncate", "delete", "grow"])
@pytest.mark.parametrize("role", ["weights", "state"])
def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_with_one_note(tmp_path, damage, role):
    store = _store(tmp_path)
    path = store.paths(3)[role]
    if damage == "bit-flip":
        _flip(path)
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:-2])
    elif damage == "grow":
        path.write_bytes(path.read_bytes() + b"\0")
    else:
        path.unlink()
    notes = []
    checkpoint = store.newest(note=notes.append)
    assert checkpoint.step == 2 and checkpoint.state == store.paths(2)["state"]
    assert len(notes) == 1 and "step 3" in notes[0] and "falling back to step 2" in notes[0] and path.name in notes[0]


def test_no_intact_checkpoint_is_an_error_naming_each_problem(tmp_path):
    store = _store(tmp_path)
    _flip(store.paths(3)["state"])
    store.paths(2)["weights"].unlink()
    with pytest.raises(CheckpointError, match=r"no intact checkpoint .*sha256.*step 2: .*missing"):
        store.newest()


def test_a_corrupt_manifest_falls_back_to_the_newest_files_with_a_note(tmp_path):
    store = _store(tmp_path)
    (tmp_path / MANIFEST).write_text('{"format": 1, "checkpoints": [{"st')
    notes = []
    assert store.newest(note=notes.append).step == 3
    assert len(notes) == 1 and "unreadable manifest" in notes[0]


def test_an_intact_store_notes_nothing(tmp_path):
    notes = []
    assert _store(tmp_path).newest(note=notes.append).step == 3 and notes == []
    assert CheckpointStore(tmp_path / "empty").newest() is None


def test_resume_after_a_bit_flip_in_the_newest_state_matches_an_uninterrupted_run(tmp_path):
    straight = Trainer(tiny(tmp_path / "a", steps=5, checkpoint_every=1)).fit()
    first = Trainer(tiny(tmp_path / "b", steps=5, checkpoint_every=1))
    first.events.stepped = lambda row: setattr(first, "stop_requested", row["step"] >= 3)
    assert first.fit().step == 3
    run = first.run.path
    _flip(CheckpointStore(run).paths(3)["state"], at=-100)  # in the tensor payload: only sha256 notices
    notes = []
    resumed = Trainer(TrainConfig.load(run / "config.json"), run_path=run, resume=True, events=Notes(notes))
    assert resumed.step == 2 and "falling back to step 2" in notes[0]  # one interval lost, not the run
    result = resumed.fit()
    assert result.status == "completed" and read_metadata(run / LAST)["step"] == 5
    a, b = read_tensors(straight.run_dir / LAST), read_tensors(run / LAST)
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if "loss" in r] == [1, 2, 3, 4, 5]  # step 3 re-logged once, not twice


def test_a_commit_after_a_corrupt_manifest_writes_a_fresh_one(tmp_path):
    store = _store(tmp_path)
    (tmp_path / MANIFEST).write_text("not json")
    store.commit(4, _write("weights 4"), _write("state 4"))
    assert [e["step"] for e in json.loads((tmp_path / MANIFEST).read_text())["checkpoints"]] == [4]
    assert store.newest().step == 4


def test_after_a_fallback_the_damaged_step_leaves_the_manifest(tmp_path):
    store = _store(tmp_path)  # steps 3, 2
    _flip(store.paths(3)["state"])
    assert store.newest().step == 2
    store.commit(3, _write("weights 3 again"), _write("state 3 again"))  # the resumed run redoes step 3 …
    store.commit(4, _write("weights 4"), _write("state 4"))  # … and goes on
    assert [e["step"] for e in json.loads((tmp_path / MANIFEST).read_text())["checkpoints"]] == [4, 3]
    store.commit(2, _write("weights 2b"), _write("state 2b"))  # a run resumed further back: newer steps are history
    assert [e["step"] for e in json.loads((tmp_path / MANIFEST).read_text())["checkpoints"]] == [2]


def test_keep_checkpoints_keeps_the_newest_steps_for_averaging(tmp_path):
    result = Trainer(tiny(tmp_path / "a", steps=4, checkpoint_every=1, keep_checkpoints=3)).fit()
    folder = result.run_dir / "checkpoints"
    assert sorted(p.name for p in folder.glob("step-*.safetensors") if ".train." not in p.name) == [
        f"step-{s:08d}.safetensors" for s in (2, 3, 4)
    ]
    manifest = json.loads((result.run_dir / MANIFEST).read_text())
    assert [e["step"] for e in manifest["checkpoints"]] == [4, 3, 2]
    assert TrainConfig.load(result.run_dir / "config.json").keep_checkpoints == 3  # a resume keeps keeping 3
    with pytest.raises(ConfigError, match="--keep-checkpoints must be a whole number ≥ 1"):
        TrainConfig(keep_checkpoints=0)
