"""Validation during training: several val sets scored apart, their means, and best-checkpoint selection."""

from __future__ import annotations

import json

import pytest

from ninet.checkpoint import read_metadata
from ninet.errors import ConfigError
from ninet.train import TrainConfig, Trainer
from ninet.train.datasets import evenly_spaced, spec_label
from ninet.train.run_dir import BEST, METRICS
from ninet.train.trainer import mean_over_sets
from tests.train.test_trainer import tiny

#: two cheap sets with ground truth that are not the same scenes: held-out seeds, and another seed range
_A, _B = "synth:2@64x128@val", "synth:3@64x128@seed=11"


def _val_rows(run) -> list[dict]:
    rows = [json.loads(line) for line in (run / METRICS).read_text().splitlines() if line.strip()]
    return [r for r in rows if r.get("split") == "val"]


def test_mean_over_sets_weighs_each_set_once():
    sets = [{"epe": 1.0, "bad2": 50.0, "pixels": 10}, {"epe": 4.0, "bad2": 10.0, "pixels": 1000}]
    assert mean_over_sets(sets) == {"epe": 2.5, "bad2": 30.0, "pixels": 1010}  # not pixel-weighted (≈ 3.97 px)
    empty = {"epe": None, "bad2": None, "pixels": 0}
    assert mean_over_sets([sets[0], empty]) == {"epe": None, "bad2": None, "pixels": 10}


@pytest.mark.parametrize("n,k", [(10, 4), (7, 7), (3, 8), (100, 8), (9, 2), (1, 5)])
def test_evenly_spaced_spreads_over_the_whole_set(n, k):
    chosen = evenly_spaced(n, k)
    assert len(chosen) == min(n, k) and chosen == sorted(set(chosen)) and chosen[0] == 0 and chosen[-1] < n
    gaps = [b - a for a, b in zip(chosen, chosen[1:])]
    assert not gaps or max(gaps) - min(gaps) <= 1  # equal steps, up to rounding
    assert n - chosen[-1] <= (max(gaps) + 1 if gaps else n)  # and the last chosen pair is as near the end


def test_spec_labels_are_folder_names_unless_that_is_ambiguous():
    specs = ("middlebury:/d/middlebury2005_2006", "drivingstereo:/d/drivingstereo@test", "folder:/x/drivingstereo")
    assert spec_label(specs[0], specs) == "middlebury2005_2006"
    assert spec_label(specs[1], specs) == specs[1] and spec_label(specs[2], specs) == specs[2]
    assert spec_label("synth:8@64x128", ("synth:8@64x128",)) == "synth"


def test_old_configs_with_one_val_string_and_no_select():
    config = TrainConfig.from_dict({**tiny("/tmp/x").to_dict(), "val": "synth:2@val"})
    assert config.val == ("synth:2@val",)
    values = tiny("/tmp/x").to_dict()
    del values["select"]
    assert TrainConfig.from_dict(values).select == "epe"  # a run from before --select kept choosing by EPE


def test_bad_select_is_one_line():
    with pytest.raises(ConfigError, match="--select must be one of bad2, epe"):
        tiny("/tmp/x", select="bad5")


def test_two_val_sets_are_scored_apart_and_best_is_the_lowest_mean(tmp_path, select="bad2"):
    result = Trainer(tiny(tmp_path, val=(_A, _B), val_every=1, select=select)).fit()
    assert result.status == "completed"
    rows = _val_rows(result.run_dir)
    assert [r["step"] for r in rows] == [1, 2, 3]
    for row in rows:
        assert set(row["sets"]) == {_A, _B}  # both labelled "synth": the specs themselves name them
        a, b = row["sets"][_A], row["sets"][_B]
        assert 0 < a["pixels"] <= 2 * 64 * 128 and 0 < b["pixels"] <= 3 * 64 * 128  # every pair of each
        assert row["pixels"] == a["pixels"] + b["pixels"]
        for key in ("epe", "bad1", "bad2", "bad3", "d1"):
            assert row[key] == pytest.approx((a[key] + b[key]) / 2)
    scores = [r[select] for r in rows]
    first_best = rows[scores.index(min(scores))]
    best = read_metadata(result.run_dir / BEST)
    assert best["step"] == first_best["step"] and best["metrics"][select] == pytest.approx(first_best[select])
    assert result.best_score == pytest.approx(min(scores)) and result.best_epe == pytest.approx(first_best["epe"])
