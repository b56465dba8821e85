"""Run one reader on one mutant and hold it to the contract: a valid result or one NinetError line
naming the file, in under a second, within a memory budget.

Memory is measured two ways: ``tracemalloc``'s peak (every Python and NumPy allocation, the
decoded arrays included) must stay under twice the peak of reading the largest valid seed of the
type (at least 1 MiB), and the process's peak RSS (``ru_maxrss``, which also sees what OpenCV, libpng and libjpeg
allocate and touch natively) must not grow by more than that budget plus 64 MiB.
"""

from __future__ import annotations

import functools
import resource
import shutil
import time
import tracemalloc
from collections import Counter, defaultdict
from collections.abc import Callable
from itertools import count
from pathlib import Path
from typing import Any

from ninet.errors import NinetError
from tests.fuzz.mutators import Mutant

#: the contract's time limit per input
SECONDS = 1.0
#: the least budget: below it, interpreter noise (an exception and its message, a first-use import)
#: dominates; it only matters for text files of a few KB (calibration, TOML)
FLOOR_BYTES = 2**20
#: native allocations the RSS check tolerates beyond the budget (allocator slack, lazily loaded codecs)
RSS_SLACK_BYTES = 64 * 2**20
#: target → mutator family → outcome → count, for the terminal summary (tests/fuzz/conftest.py)
OUTCOMES: dict[str, dict[str, Counter]] = defaultdict(lambda: defaultdict(Counter))
#: target → the slowest read (s), the largest traced peak and RSS growth (bytes), and the budget
EXTREMES: dict[str, Counter] = defaultdict(Counter)
_names = count()


def record(target: str, seconds: float, peak: int, budget: int, rss_growth: int = 0) -> None:
    extremes = EXTREMES[target]
    extremes["seconds"] = max(extremes["seconds"], seconds)
    extremes["peak"] = max(extremes["peak"], peak)
    extremes["rss"] = max(extremes["rss"], rss_growth)
    extremes["budget"] = budget


def _rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


def measure(call: Callable[[], Any]) -> tuple[Any, BaseException | None, float, int]:
    """``(result, NinetError or None, seconds, traced peak bytes)`` of ``call()``; other exceptions propagate."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        baseline = tracemalloc.get_traced_memory()[0]
        start = time.perf_counter()
        try:
            result, error = call(), None
        except NinetError as exc:
            result, error = None, exc
        seconds = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1] - baseline
    finally:
        tracemalloc.stop()
    return result, error, seconds, peak


class Budget:
    """Twice the traced peak of reading the largest valid seed; every seed must read as valid."""

    def __init__(
        self,
        read: Callable[[Path], Any],
        check: Callable[[Any], None],
        seeds: list[tuple[str, bytes]],
        folder: Path,
        suffix: str,
    ):
        peaks = []
        for label, data in seeds:
            path = folder / f"seed-{next(_names)}{suffix}"
            path.write_bytes(data)
            result, error, _, peak = measure(functools.partial(read, path))
            assert error is None, f"valid seed {label} was refused: {error}"
            check(result)
            peaks.append(peak)
            path.unlink()
        self.bytes = max(2 * max(peaks), FLOOR_BYTES)


def write(mutant: Mutant, path: Path) -> None:
    if mutant.data is None:
        path.mkdir()
        (path / "inside.bin").write_bytes(b"not what the reader wants")
    else:
        path.write_bytes(mutant.data)


def remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def exercise(
    target: str,
    mutant: Mutant,
    folder: Path,
    suffix: str,
    read: Callable[[Path], Any],
    check: Callable[[Any], None],
    budget: Budget,
) -> str:
    """Write ``mutant``, read it, assert the contract; return ``"valid"`` or ``"error"``."""
    path = folder / f"input-{next(_names)}{suffix}"
    write(mutant, path)
    try:
        rss_before = _rss_bytes()
        result, error, seconds, peak = measure(lambda: read(path))
        rss_growth = _rss_bytes() - rss_before
    finally:
        remove(path)
    outcome = "valid" if error is None else "error"
    OUTCOMES[target][mutant.mutator.split("@")[0].split("×")[0]][outcome] += 1
    record(target, seconds, peak, budget.bytes, rss_growth)
    assert seconds < SECONDS, f"{mutant}: took {seconds:.2f} s"
    assert peak < budget.bytes, f"{mutant}: traced peak {peak / 2**20:.2f} MiB ≥ budget {budget.bytes / 2**20:.2f} MiB"
    assert rss_growth < budget.bytes + RSS_SLACK_BYTES, f"{mutant}: RSS grew {rss_growth / 2**20:.1f} MiB"
    if error is None:
        assert not mutant.must_fail, f"{mutant}: accepted, but no valid file looks like this"
        check(result)
    else:
        message = str(error)
        assert not mutant.must_pass, f"{mutant}: refused, but it is a valid file: {message}"
        assert str(path) in message and "\n" not in message, f"not one line naming {path}: {message!r}"
    return outcome
