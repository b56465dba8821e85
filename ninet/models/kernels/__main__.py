"""``python -m ninet.models.kernels``: build (or load) the fused kernels now and say whether they run."""

from __future__ import annotations

import logging
import sys

from ninet.models.kernels.loader import available, build_name, cache_root, reason


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if available():
        print(f"ninet's fused kernels are available: {cache_root() / build_name()}")
        return 0
    print(f"ninet's fused kernels are unavailable ({reason()}); the models use the reference PyTorch path")
    return 1


if __name__ == "__main__":
    sys.exit(main())
