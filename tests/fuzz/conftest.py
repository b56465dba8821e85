"""The fuzz suites' outcome counts, printed after the run (``pytest -q tests/fuzz``)."""

from tests.fuzz.harness import EXTREMES, OUTCOMES


def pytest_terminal_summary(terminalreporter):
    if not OUTCOMES:
        return
    terminalreporter.section("fuzzed inputs: outcome per file type and mutator")
    for target, families in sorted(OUTCOMES.items()):
        total = sum(sum(c.values()) for c in families.values())
        valid = sum(c["valid"] for c in families.values())
        extremes = EXTREMES.get(target)
        measured = (
            f"; slowest {extremes['seconds'] * 1000:.0f} ms, traced peak ≤ {extremes['peak'] / 2**20:.2f} MiB"
            f" (budget {extremes['budget'] / 2**20:.2f} MiB), RSS growth ≤ {extremes['rss'] / 2**20:.1f} MiB"
            if extremes
            else ""
        )
        terminalreporter.write_line(
            f"{target}: {total} inputs, {valid} valid, {total - valid} project errors{measured}"
        )
        for family, counts in sorted(families.items()):
            terminalreporter.write_line(f"    {family:<22} valid {counts['valid']:>4}   error {counts['error']:>4}")
