import os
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


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture
def fixtures() -> Path:
    if not FIXTURES.is_dir():
        pytest.skip(f"real stereo fixtures not found at {FIXTURES} (set NINET_FIXTURES)")
    return FIXTURES
