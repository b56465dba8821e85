import json

import pytest

from ninet.ablate import PAPER_TABLE1, AblationPlan, AblationRow, markdown_table, orderings, run_ablation
from ninet.errors import ConfigError
from ninet_cli.main import main


def _row(variant, epe):
    return AblationRow(variant, variant, True, False, False, "none", 10, 1.0, epe, 1.0, 1.0, 1.0, 1.0)


def test_orderings_state_whether_each_claim_holds():
    lines = orderings([_row("baseline", 2.0), _row("r", 1.5), _row("arl", 1.6), _row("ldp", 1.0), _row("ndp", 1.0)])
    assert "R helps: r < baseline: holds (1.500 vs 2.000 px)" in lines[0]
    assert "does not hold (1.600 vs 1.500 px)" in lines[1]
    assert "holds (1.000 vs 1.000 px)" in lines[2]  # equal counts as NDP ≥ LDP
    assert len(lines) == 3  # no arl-ndp / arl-ldp rows: those claims are not stated


@pytest.fixture(scope="module")
def ablation(tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    plan = AblationPlan(("baseline", "r"), budget=2, crop=(64, 128), batch_size=1, val_count=2, out=str(out))
    return plan, run_ablation(plan)


def test_every_variant_gets_the_same_budget_and_the_same_held_out_set(ablation):
    plan, rows = ablation
    assert [r.variant for r in rows] == ["baseline", "r"] and all(r.steps == 2 for r in rows)
    assert all(r.epe is not None and r.epe > 0 and 0 <= r.p3 <= r.p1 <= 100 for r in rows)
    saved = json.loads((plan and __import__("pathlib").Path(plan.out) / "ablation.json").read_text())
    assert saved["eval_spec"] == "synth:2@256x512@val" and len(saved["rows"]) == 2
    assert rows[0].normal_branch is False and rows[1].normal_branch is True


def test_the_table_has_the_paper_numbers_where_the_spec_quotes_them(ablation):
    plan, rows = ablation
    text = markdown_table(rows, plan, "ninet ablate --budget 2")
    epe, p1, p3 = PAPER_TABLE1["baseline"]
    assert f"{epe:.2f} / {p1:.2f} / {p3:.2f}" in text and "not quoted in the spec" in text
    assert "| baseline | Baseline | – | – | – | – |" in text and "Command: `ninet ablate --budget 2`" in text


def test_rerun_resumes_and_a_larger_budget_continues(ablation):
    plan, _ = ablation
    metrics = __import__("pathlib").Path(plan.out) / "baseline" / "metrics.jsonl"
    before = metrics.read_text()
    again = run_ablation(AblationPlan(("baseline",), budget=2, crop=(64, 128), batch_size=1, val_count=2, out=plan.out))
    assert again[0].steps == 2 and metrics.read_text() == before  # finished: nothing retrained
    longer = run_ablation(AblationPlan(("baseline",), budget=3, crop=(64, 128), batch_size=1, val_count=2, out=plan.out))
    assert longer[0].steps == 3
    steps = [json.loads(line)["step"] for line in metrics.read_text().splitlines() if '"step"' in line]
    assert max(steps) == 3


def test_milestones_reach_every_run_and_the_table_and_a_rerun_cannot_change_them(tmp_path):
    plan = AblationPlan(("baseline",), budget=4, crop=(64, 128), batch_size=1, val_count=1, out=str(tmp_path),
                        milestones=(0.5, 0.75, 0.9))  # fmt: skip
    rows = run_ablation(plan)
    saved = json.loads((tmp_path / "baseline" / "config.json").read_text())["train"]
    assert saved["milestones"] == [0.5, 0.75, 0.9] and saved["steps"] == 4
    logged = [json.loads(line) for line in (tmp_path / "baseline" / "metrics.jsonl").read_text().splitlines()]
    expected = {1: 1e-3, 2: 1e-3, 3: 4e-4, 4: 1e-4}  # milestones at steps ceil(4 × 0.5) = 2 and ceil(4 × 0.75) = 3
    lrs = {row["step"]: row["lr"] for row in logged if "lr" in row}
    assert lrs and all(lr == pytest.approx(expected[step]) for step, lr in lrs.items()), lrs
    assert "×0.4 / ×0.1 / ×0.04 from 50/75/90 % of the steps" in markdown_table(rows, plan)
    assert "the paper's milestones scaled to the budget: ×0.4 / ×0.1 / ×0.04 from 13/27/67 %" in markdown_table(
        rows, AblationPlan(("baseline",), budget=4))
    with pytest.raises(ConfigError, match="an ablation keeps one schedule"):
        run_ablation(AblationPlan(("baseline",), budget=5, crop=(64, 128), batch_size=1, val_count=1, out=str(tmp_path),
                                  milestones=(0.6, 0.8, 0.9)))  # fmt: skip


@pytest.mark.parametrize("args, message", [(["--variants", "nope"], "nope"), (["--budget", "0"], "--budget"),
                                           (["--milestones", "0.9,0.5,0.7"], "--milestones")])  # fmt: skip
def test_bad_arguments_exit_2_with_one_line(args, message, tmp_path, capsys):
    assert main(["ablate", "--out", str(tmp_path / "a"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
