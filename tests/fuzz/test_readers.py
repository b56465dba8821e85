"""Every reader against ≥ 200 mutants of each valid seed type: a valid result or one NinetError line."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import SOAK
from tests.fuzz.harness import Budget, exercise
from tests.fuzz.targets import TARGETS

FAST = settings(max_examples=80, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
LONG = settings(max_examples=2000 if SOAK else 150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def budgets(folder):
    """One budget per target, from its valid seeds (which must all read as valid)."""
    cache = {}

    def budget(name):
        if name not in cache:
            target = TARGETS[name]
            cache[name] = Budget(target.read, target.check, target.seeds(), folder, target.suffix)
        return cache[name]

    return budget


def _run(name, data, folder, budgets):
    target = TARGETS[name]
    mutant = data.draw(target.mutants(), label="mutant")
    exercise(name, mutant, folder, target.suffix, target.read, target.check, budgets(name))


@pytest.mark.parametrize("name", list(TARGETS))
@FAST
@given(data=st.data())
def test_mutated_files_give_a_result_or_one_project_error(name, data, folder, budgets):
    _run(name, data, folder, budgets)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(TARGETS))
@LONG
@given(data=st.data())
def test_mutated_files_long_run(name, data, folder, budgets):
    _run(name, data, folder, budgets)
