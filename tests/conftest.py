import os
from pathlib import Path

import pytest
import torch

from ninet.registry import list_variants

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(os.environ.get("NINET_FIXTURES", ROOT.parent / "shared" / "data"))

torch.set_num_threads(min(2, os.cpu_count() or 1))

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
