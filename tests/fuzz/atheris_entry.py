"""Long coverage-guided fuzzing runs with atheris (optional; not a dependency of ninet).

    python -m tests.fuzz.atheris_entry TYPE [atheris/libFuzzer options, e.g. -max_total_time=3600 CORPUS_DIR]

TYPE is one of the hypothesis suite's targets (``image``, ``kitti-disparity-png``, ``pfm``,
``middlebury-calib``, ``kitti-calib``, ``checkpoint``, ``variant-toml``, ``npy-normals``). The
valid seeds of that type are written to ``fuzz-corpus/TYPE/`` to start from. Every input is written
to a file and read with the same reader as the hypothesis tests: a NinetError is the expected
refusal; any other exception is a crash that atheris reports with the input that caused it.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

INSTALL_HINT = (
    "atheris is not installed: `pip install atheris` (Linux/macOS, CPython ≤ 3.12; it needs a clang/libFuzzer "
    "toolchain on some platforms), then rerun; the hypothesis suite (pytest tests/fuzz) needs nothing extra"
)


def main(argv: list[str]) -> int:
    from tests.fuzz.targets import TARGETS

    if len(argv) < 2 or argv[1] not in TARGETS:
        print(
            f"usage: python -m tests.fuzz.atheris_entry TYPE [options]; TYPE one of {', '.join(TARGETS)}",
            file=sys.stderr,
        )
        return 2
    try:
        import atheris
    except ImportError:
        print(INSTALL_HINT, file=sys.stderr)
        return 2
    from ninet.errors import NinetError

    target = TARGETS[argv[1]]
    corpus = Path("fuzz-corpus") / target.name
    corpus.mkdir(parents=True, exist_ok=True)
    for label, data in target.seeds():
        (corpus / label.replace("/", "_").replace(":", "_")).write_bytes(data)
    scratch = Path(tempfile.mkdtemp(prefix="ninet-atheris-")) / f"input{target.suffix}"

    def one_input(data: bytes) -> None:
        scratch.write_bytes(data)
        try:
            target.check(target.read(scratch))
        except NinetError as exc:
            message = str(exc)
            assert "\n" not in message and str(scratch) in message, f"not one line naming the file: {message!r}"

    atheris.instrument_all()
    atheris.Setup([argv[0], *argv[2:], str(corpus)], one_input)
    atheris.Fuzz()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
