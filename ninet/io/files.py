"""Shared plumbing of the readers: a file's bytes or one ``DataError`` line, and what those bytes look like.

Every reader in :mod:`ninet.io` goes through :func:`read_bytes` (missing file, directory, empty
file, unreadable file) and, when the content is not what it expected, says what it found with
:func:`describe_start` (an HTML error page, a Git LFS pointer, a PNG where a PFM was expected, …).
Images go through :func:`decode_image`, which checks the size a header declares against the file
before OpenCV allocates anything and keeps the native decoders' messages off stderr. Writers go
through :func:`write_bytes` (parent folders created, ``OSError`` → ``DataError``); a command checks
its output paths first with :func:`check_output_file`.
"""

from __future__ import annotations

import os
import re
import tempfile
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from ninet.errors import DataError
from ninet.io._headers import Declared, declared_size

if TYPE_CHECKING:
    import numpy as np

LFS_POINTER = b"version https://git-lfs"

#: leading bytes → what a file starting with them is
_SIGNATURES: list[tuple[bytes, str]] = [
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"\x93NUMPY", "a NumPy .npy array"),
    (b"PK\x03\x04", "a zip archive (.npz?)"),
    (b"\x1f\x8b", "a gzip-compressed file"),
    (b"II*\x00", "a TIFF image"),
    (b"MM\x00*", "a TIFF image"),
    (b"P5", "a PGM image"),
    (b"P6", "a PPM image"),
    (b"PF", "a colour PFM"),
    (b"Pf", "a greyscale PFM"),
]


def read_bytes(path: str | os.PathLike, what: str) -> tuple[Path, bytes]:
    """Return ``(Path(path), content)``, or raise one ``DataError`` line starting with the path.

    Args:
        path: the file to read.
        what: the expected format, for the messages (e.g. ``"PFM"``).
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(f"{path}: is a directory, expected a {what} file")
    if not path.exists():
        raise DataError(f"{path}: no such file (expected a {what} file)")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise DataError(f"{path}: cannot read: {error.strerror or error}") from error
    if not data:
        raise DataError(f"{path}: empty file (0 bytes), expected a {what} file")
    return path, data


def describe_start(data: bytes) -> str:
    """Say in a few words what ``data`` looks like, e.g. ``"a Git LFS pointer, not the data (run 'git lfs pull')"``."""
    if not data:
        return "an empty file"
    if data.startswith(LFS_POINTER):
        return "a Git LFS pointer, not the data (run 'git lfs pull')"
    stripped = data[:512].lstrip(b"\xef\xbb\xbf \t\r\n")
    if stripped.startswith(b"<"):
        lowered = stripped[:200].lower()
        kind = "an HTML page" if b"html" in lowered or lowered.startswith(b"<!doctype") else "an XML/HTML document"
        return f"{kind} (a failed download?), starting {preview(stripped)}"
    for signature, name in _SIGNATURES:
        if data.startswith(signature):
            return name
    return f"starts with {preview(data)}"


def preview(data: bytes, size: int = 16) -> str:
    head = data[:size]
    text = head.decode("ascii", errors="replace")
    if all(c.isprintable() or c in "\r\n\t" for c in text) and "\ufffd" not in text:
        return repr(text) + ("…" if len(data) > size else "")
    return f"bytes {head.hex(' ')}" + (" …" if len(data) > size else "")


def decode_image(path: Path, data: bytes, what: str) -> np.ndarray:
    """Decode ``data`` with ``cv2.imdecode(..., IMREAD_UNCHANGED)``: the stored bit depth and channels, BGR(A) order.

    The size a PNG, JPEG or PNM header declares is checked against the file's length first
    (:mod:`ninet.io._headers`), so a corrupt header never makes OpenCV allocate a huge image; a
    JPEG declaring far more pixels than its bytes usually hold is test-decoded at 1/8 scale first.
    What libpng, libjpeg or OpenCV print while decoding is kept off stderr and, for a file that
    does not decode, quoted in the message.

    Raises:
        DataError: the file is not an image OpenCV can decode (says what it looks like), declares
        more pixels than it can hold, or is a JPEG whose data ends before the image does.
    """
    import cv2  # here, not at the top: atomic_write and the text readers need neither OpenCV nor NumPy
    import numpy as np
    declared = declared_size(data)
    if declared is not None and len(data) < declared.min_bytes:
        raise DataError(
            f"{path}: cannot decode as {what}: a {declared.format} image that is truncated or corrupt: its header "
            f"declares {declared.width}×{declared.height}, which needs at least {declared.min_bytes} bytes "
            f"({declared.rule}), but the file has {len(data)}"
        )
    buffer = np.frombuffer(data, dtype=np.uint8)
    try:
        suspicious = declared is not None and declared.decoded_bytes > _JPEG_PRECHECK_RATIO * len(data)
        if suspicious and declared.format == "JPEG":  # decode 1/64 of the pixels first: cheap even if the header lies
            _, notes = _imdecode(buffer, cv2.IMREAD_REDUCED_GRAYSCALE_8)
            _refuse_short_jpeg(path, what, declared, notes)
        image, notes = _imdecode(buffer, cv2.IMREAD_UNCHANGED)
    except cv2.error as error:  # OpenCV raises for some malformed headers instead of returning None
        raise DataError(f"{path}: cannot decode as {what}: {describe_start(data)} ({len(data)} bytes)") from error
    if image is None:
        found = describe_start(data)
        hint = " that is truncated or corrupt" if found.startswith(("a PNG", "a JPEG", "a PGM", "a PPM")) else ""
        note = _decoder_note(notes)
        note = f"; {note}" if note else ""
        raise DataError(f"{path}: cannot decode as {what}: {found}{hint} ({len(data)} bytes){note}")
    if declared is not None and declared.format == "JPEG":
        _refuse_short_jpeg(path, what, declared, notes)
    return image


#: declared pixels per file byte above which a JPEG is test-decoded at 1/8 scale first (photos: ≈ 3–15)
_JPEG_PRECHECK_RATIO = 16
_JPEG_SHORT = "premature end of data segment"
#: one process-wide lock: file descriptor 2 is redirected while a decoder runs
_NATIVE_LOCK = threading.Lock()


def _imdecode(buffer: np.ndarray, flags: int) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode(buffer, flags)`` and what the native decoders wrote to stderr meanwhile."""
    import cv2
    with _NATIVE_LOCK:
        try:
            sink = tempfile.TemporaryFile()
        except OSError:  # no writable temporary folder: decode without capturing
            return cv2.imdecode(buffer, flags), ""
        with sink:
            try:
                saved = os.dup(2)
            except OSError:  # no stderr to protect
                return cv2.imdecode(buffer, flags), ""
            try:
                os.dup2(sink.fileno(), 2)
                image = cv2.imdecode(buffer, flags)
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            sink.seek(0)
            return image, sink.read(4096).decode("utf-8", "replace")


def _decoder_note(notes: str) -> str:
    """The last line a decoder printed, shortened: ``"libpng: Not enough image data"``."""
    lines = [line.strip() for line in notes.splitlines() if line.strip()]
    if not lines:
        return ""
    line = lines[-1]
    opencv = re.search(r"error: \(-?\d+:[^)]*\) (.*?)(?: in function|$)", line)
    if opencv:
        line = f"OpenCV: {opencv.group(1)}"
    return line.replace("libpng error: ", "libpng: ")[:160]


def _refuse_short_jpeg(path: Path, what: str, declared: Declared, notes: str) -> None:
    if _JPEG_SHORT in notes:
        raise DataError(
            f"{path}: cannot decode as {what}: a JPEG image that is truncated or corrupt: its data ends before the "
            f"{declared.width}×{declared.height} image its header declares (libjpeg: {_JPEG_SHORT})"
        )


def describe_image(image: np.ndarray) -> str:
    """``"8-bit 3-channel"``, ``"16-bit single-channel"``, … for a decoded image."""
    import numpy as np

    depth = {np.dtype(np.uint8): "8-bit", np.dtype(np.uint16): "16-bit"}.get(image.dtype, f"{image.dtype}")
    channels = 1 if image.ndim == 2 else image.shape[2]
    return f"{depth} {'single' if channels == 1 else channels}-channel"


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, write, suffix: str = ".tmp", sync: bool = True) -> Path:
    """Create ``path`` atomically: ``write(tmp)`` fills a temporary file beside it (``.NAME.XXXX`` +
    ``suffix``), which is fsynced and renamed over ``path``. A reader never sees a half-written file,
    and a failed or killed write leaves the previous file as it was (and at most a temporary file).

    The file gets the mode a plain ``open()`` would give it (or the replaced file's mode).

    Args:
        path: the file to create or replace (parent folders are created).
        write: called with the temporary path; raises to abandon the write.
        suffix: the temporary file's ending (writers that choose the format by extension need the real one).
        sync: fsync the file and its folder (durability across a power cut, not only a kill).

    Raises:
        DataError: the file cannot be written (permissions, not a folder, disk full, …).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
        os.close(fd)
    except OSError as error:
        raise DataError(f"{path}: cannot write: {error.strerror or error}") from error
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask())
        if sync:
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
        os.replace(tmp, path)
        if sync:
            dir_fd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
    except OSError as error:
        raise DataError(f"{path}: cannot write: {error.strerror or error}") from error
    finally:
        tmp.unlink(missing_ok=True)
    return path


def check_output_file(path: str | os.PathLike, extensions: tuple[str, ...], what: str) -> Path:
    """Refuse, before any work, a file path that :func:`atomic_write` could not create.

    Checks that ``path`` is not a folder, its extension (case-insensitive), and that its parent
    folder exists, or can be created (:func:`atomic_write` creates missing folders): the nearest
    existing ancestor is a folder this process may write into. Nothing is created.

    Args:
        path: the file a command will write.
        extensions: accepted endings, lower case with the dot (``(".ply", ".pcd")``).
        what: the kind of file, for the messages (``"point-cloud"``, ``"preview"``).

    Returns:
        ``Path(path)``.

    Raises:
        DataError: one line starting with the path: another extension (lists the supported ones), a
        folder, a parent that is a file, or a folder that is not writable.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(f"{path}: is a folder, expected the name of a {what} file to write")
    if path.suffix.lower() not in extensions:
        found = repr(path.suffix) if path.suffix else "(none)"
        raise DataError(f"{path}: unsupported {what} extension {found}; supported: {', '.join(extensions)}")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise DataError(f"{path}: cannot write: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise DataError(f"{path}: cannot write: the folder {parent} is not writable")
    return path


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_write`), creating parent folders.

    Raises:
        DataError: the file cannot be written (permissions, not a folder, disk full, …).
    """
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))

