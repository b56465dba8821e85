"""Shared assertions for the readers' bad-input tests."""

import tracemalloc

import pytest

from ninet.errors import DataError

#: the most Python-visible memory (numpy arrays included) a rejected read may allocate;
#: a reader that trusted a huge declared size before checking it would blow far past this
PEAK_LIMIT_BYTES = 64 * 2**20


def raises_data_error(read, path, *args) -> str:
    """Call ``read(path, *args)``: it must raise one single-line DataError starting with the path,
    without allocating ``PEAK_LIMIT_BYTES`` or more on the way. Returns the message."""
    already_tracing = tracemalloc.is_tracing()
    if already_tracing:
        tracemalloc.reset_peak()
    else:
        tracemalloc.start()
    try:
        baseline = tracemalloc.get_traced_memory()[0]
        with pytest.raises(DataError) as info:
            read(path, *args)
        peak = tracemalloc.get_traced_memory()[1] - baseline
    finally:
        if not already_tracing:
            tracemalloc.stop()
    assert peak < PEAK_LIMIT_BYTES, f"rejecting {path} allocated {peak / 2**20:.1f} MiB"
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    return message
