"""Dataset folders with one file mutated, deleted or replaced by a directory: ``ninet data check``'s
report and every sample load either succeed or raise one NinetError line naming the bad file."""

from __future__ import annotations

import functools
import shutil
from itertools import count

import pytest
from hypothesis import HealthCheck, given, settings

from ninet.errors import NinetError
from tests.conftest import SOAK
from tests.fuzz.harness import OUTCOMES, SECONDS, measure, record
from tests.fuzz.trees import mutated_tree, read_dataset, trees, write_tree

FAST = settings(max_examples=80, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
#: ≥ 200 per folder layout (four layouts) on top of the fast run's 200
LONG = settings(max_examples=1000 if SOAK else 300, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
_names = count()


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-datasets")


@pytest.fixture(scope="module")
def budget(folder):
    """Twice the traced peak of reading the largest valid tree (at least 1 MiB); every tree must read as valid."""
    peaks = []
    for name, (kind, files) in trees().items():
        root = folder / f"valid-{name}"
        write_tree(root, files)
        (report, samples), error, _, peak = measure(functools.partial(read_dataset, f"{kind}:{root}"))
        assert error is None and not report["problems"] and samples, f"valid tree {name}: {error or report['problems']}"
        peaks.append(peak)
    return max(2 * max(peaks), 2**20)


@FAST
@given(case=mutated_tree())
def test_mutated_dataset_folders_give_a_report_or_one_project_error(case, folder, budget):
    _exercise(case, folder, budget)


@pytest.mark.slow
@LONG
@given(case=mutated_tree())
def test_mutated_dataset_folders_long_run(case, folder, budget):
    _exercise(case, folder, budget)


def _exercise(case, folder, budget):
    name, relative, mutant = case
    kind, files = trees()[name]
    root = folder / f"tree-{next(_names)}"
    write_tree(root, files, relative, mutant, delete=mutant is None)
    try:
        result, error, seconds, peak = measure(lambda: read_dataset(f"{kind}:{root}"))
    finally:
        shutil.rmtree(root)
    family = "delete" if mutant is None else mutant.mutator.split("@")[0].split("×")[0]
    OUTCOMES[f"dataset-folder ({name})"][family]["valid" if error is None else "error"] += 1
    record(f"dataset-folder ({name})", seconds, peak, budget)
    assert seconds < SECONDS and peak < budget, f"{seconds:.2f} s, {peak / 2**20:.2f} MiB"
    if error is None:
        report, _ = result
        assert all("\n" not in problem and str(root) in problem for problem in report["problems"])
        return
    message = str(error)
    assert isinstance(error, NinetError) and "\n" not in message
    named = str(root) if mutant is None else str(root / relative)
    assert named in message, f"{message!r} does not name {named}"
