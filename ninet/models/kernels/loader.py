"""Builds the fused C++ kernels on first use (``torch.utils.cpp_extension``) and caches them per CPU.

The build is compiled for the host CPU (``-march=native``), so the cache folder's name carries a
fingerprint of the CPU's instruction-set flags, of the Python, torch and compiler-flag versions and of
the sources' contents: a cache shared with another machine (a copied home folder, a network drive) is
never loaded on a CPU it was not built for, an edited source gets a new folder, and two checkouts of
the same sources share one build. A finished build is imported directly (no compiler, no lock); a
build runs under an OS file lock (``fcntl.flock``), which the kernel releases when its holder dies, so a
process killed while compiling (a SIGKILL, a timeout) never leaves the next one waiting on torch's
``lock`` file forever: that stale file is removed before the next build. The cache lies
under ``$NINET_KERNELS_CACHE`` or ``~/.cache/ninet/kernels`` (``$XDG_CACHE_HOME`` honoured);
``python -m ninet.models.kernels`` builds it ahead of time (at install). ``NINET_KERNELS=0`` switches
the fused path off; without a compiler or ninja, or when the build fails, :func:`available` is False,
:func:`reason` says why, and the models use their reference PyTorch path.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import logging
import os
import platform
import shutil
import sys
import threading
from pathlib import Path
from types import ModuleType

import torch

from ninet.errors import NinetError
from ninet.runtime import cpu_flags

log = logging.getLogger(__name__)

#: the environment variable that switches the fused kernels off ("0", "false", "off", "no")
ENV_SWITCH = "NINET_KERNELS"
#: the environment variable that moves the build cache
ENV_CACHE = "NINET_KERNELS_CACHE"
SOURCE_DIR = Path(__file__).resolve().parent
SOURCES = ("deform.cpp", "propagate.cpp", "warp.cpp", "window.cpp", "band.cpp", "bind.cpp")
HEADERS = ("common.h",)
#: written into a build folder once its library has been built and loaded: the import needs no compiler
DONE_STAMP = "built"
#: optimisation flags that keep NaN/inf semantics (no -ffinite-math-only) but let reductions vectorise
OPT_FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math", "-fassociative-math", "-fno-signed-zeros")

_lock = threading.Lock()
_module: ModuleType | None = None
_reason: str | None = None
_tried = False


def enabled() -> bool:
    """Whether ``NINET_KERNELS`` allows the fused kernels (on unless set to 0/false/off/no)."""
    return os.environ.get(ENV_SWITCH, "1").strip().lower() not in ("0", "false", "off", "no")


def _cpu_flags() -> str:
    """The CPU's instruction-set flags (Linux ``/proc/cpuinfo``), else the platform's processor string."""
    flags = cpu_flags()
    return " ".join(sorted(flags)) if flags is not None else platform.processor()


def build_name() -> str:
    """The extension's name: a digest of the CPU flags, the interpreter, torch, the compiler flags and the
    sources' and headers' contents (not their paths: checkouts of the same sources share a build)."""
    digest = hashlib.sha256()
    for part in (_cpu_flags(), platform.machine(), sys.version, torch.__version__, " ".join(_flags()[0])):
        digest.update(part.encode() + b"\0")
    for source in (*SOURCES, *HEADERS):
        digest.update(source.encode() + b"\0" + (SOURCE_DIR / source).read_bytes() + b"\0")
    return f"ninet_kernels_{digest.hexdigest()[:16]}"


def cache_root() -> Path:
    """Where builds are cached: ``$NINET_KERNELS_CACHE``, else ``$XDG_CACHE_HOME/ninet/kernels`` (``~/.cache``)."""
    if os.environ.get(ENV_CACHE):
        return Path(os.environ[ENV_CACHE])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "ninet" / "kernels"


def _openmp() -> bool:
    """Whether ATen parallelises with OpenMP (then the kernels' ``at::parallel_for`` needs ``-fopenmp``)."""
    return "parallel backend: OpenMP" in torch.__config__.parallel_info()


def _flags() -> tuple[list[str], list[str]]:
    omp = ["-fopenmp"] if _openmp() else []
    return [*OPT_FLAGS, *omp], omp


def _find_tools() -> str | None:
    """None when a C++ compiler and ninja are reachable (ninja from the ``ninja`` wheel if need be), else why not."""
    from torch.utils import cpp_extension

    compiler = os.environ.get("CXX", "c++")
    if shutil.which(compiler) is None:
        return f"no C++ compiler: {compiler!r} is not on PATH"
    if not cpp_extension.is_ninja_available():
        try:
            import ninja  # the PyPI wheel ships the binary
        except ImportError:
            return "ninja is not installed (pip install ninja)"
        os.environ["PATH"] = ninja.BIN_DIR + os.pathsep + os.environ.get("PATH", "")
        if not cpp_extension.is_ninja_available():
            return "ninja is installed but does not run"
    return None


@contextlib.contextmanager
def exclusive(path: Path):
    """Holds an exclusive ``flock`` on ``path`` (created if need be) for the block; waits for another holder.

    The operating system drops the lock when its holder's process ends, however it ends, so a holder that
    was killed never blocks the next one (unlike a lock *file*, whose existence is the lock). Without
    ``fcntl`` (Windows) the block runs unlocked.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a") as handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def _import(name: str, library: Path) -> ModuleType:
    """Imports a built extension library as the Python module ``name``."""
    spec = importlib.util.spec_from_file_location(name, library)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import {library}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _build() -> ModuleType:
    name = build_name()
    directory = cache_root() / name
    library = directory / f"{name}.so"
    if (directory / DONE_STAMP).exists() and library.exists():
        return _import(name, library)  # built before: no compiler, no lock
    directory.mkdir(parents=True, exist_ok=True)
    with exclusive(directory / "build.lock"):
        if (directory / DONE_STAMP).exists() and library.exists():
            return _import(name, library)  # another process built it while this one waited
        # Holding the flock, no other ninet process is inside torch's build here: a ``lock`` file is what a
        # killed builder left behind, and torch would wait on it forever.
        (directory / "lock").unlink(missing_ok=True)
        missing = _find_tools()
        if missing is not None:
            raise _NoTools(missing)
        module = _compile(name, directory)
        (directory / DONE_STAMP).write_text(f"{library.name}\n")
        return module


def _compile(name: str, directory: Path) -> ModuleType:
    """Compiles (or lets ninja bring up to date) the extension in ``directory`` and imports it."""
    from torch.utils import cpp_extension

    log.warning("compiling ninet's fused CPU kernels into %s (once per machine, a few minutes)", directory)
    cflags, ldflags = _flags()
    return cpp_extension.load(
        name=name,
        sources=[str(SOURCE_DIR / source) for source in SOURCES],
        extra_cflags=cflags,
        extra_ldflags=ldflags,
        build_directory=str(directory),
        with_cuda=False,
        verbose=False,
    )


class _NoTools(Exception):
    """No C++ compiler or ninja here (and no finished build to import)."""


def extension() -> ModuleType | None:
    """The compiled kernels, built or loaded on the first call (whatever ``NINET_KERNELS`` says); None when
    they cannot be built here (see :func:`reason`)."""
    global _module, _reason, _tried
    with _lock:
        if not _tried:
            _tried = True
            try:
                _module = _build()
            except _NoTools as exc:
                _reason = str(exc)
            except Exception as exc:  # a compiler error, a missing header, an unloadable library
                lines = str(exc).strip().splitlines() or [type(exc).__name__]
                _reason = f"the build failed ({type(exc).__name__}: {lines[0][:300]})"
                log.warning("ninet's fused kernels are unavailable, using the reference path: %s", _reason)
    return _module


def require() -> ModuleType:
    """:func:`extension`, or NinetError saying why the kernels cannot be built."""
    module = extension()
    if module is None:
        raise NinetError(f"ninet's fused kernels are unavailable: {_reason}")
    return module


def available() -> bool:
    """Whether the fused kernels are enabled (``NINET_KERNELS``) and built; builds them on the first call."""
    return enabled() and extension() is not None


def reason() -> str | None:
    """Why :func:`available` is False (None when it is True)."""
    if not enabled():
        return f"switched off by {ENV_SWITCH}={os.environ.get(ENV_SWITCH)}"
    extension()
    return _reason
