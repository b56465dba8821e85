import os
import signal
from pathlib import Path

import pytest
import torch

from ninet.registry import list_variants

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(os.environ.get("NINET_FIXTURES", ROOT.parent / "shared" / "data"))

#: ``NINET_SOAK=1``: the long versions of the soak tests (21 kill trials, 300 containment steps,
#: 2000 fuzz examples per reader); CI and the README's command run the default sizes
SOAK = os.environ.get("NINET_SOAK") == "1"
#: intra-op threads of a test and of the `ninet` processes tests start
THREADS = min(2, os.cpu_count() or 1)
torch.set_num_threads(THREADS)

#: every registered variant: zoo tests are parametrised over the registry
VARIANTS = list_variants()


#: a test running longer than this fails, naming itself, instead of hanging the run (a stuck subprocess or lock)
TEST_LIMIT_S = 3600 if SOAK else 600


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(autouse=True)
def _time_limit(request):
    if not hasattr(signal, "SIGALRM"):  # not POSIX: no limit
        yield
        return

    def expire(signum, frame):
        raise TimeoutError(f"{request.node.nodeid} ran past {TEST_LIMIT_S} s (a hung subprocess or lock?)")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(TEST_LIMIT_S)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def fixtures() -> Path:
    if not FIXTURES.is_dir():
        pytest.skip(f"real stereo fixtures not found at {FIXTURES} (set NINET_FIXTURES)")
    return FIXTURES
