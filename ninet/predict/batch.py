"""``ninet infer``'s library code: the pairs of the arguments, the output folder checked before any
computing, and a batch that goes on past a bad pair and lists the failures at the end."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ninet.errors import DataError, NinetError
from ninet.predict.base import Predictor


def find_pairs(left: Path | None, right: Path | None, left_glob: str | None, right_glob: str | None) -> list[tuple[str, Path, Path]]:
    """``[(name, left, right)]`` of two images, two folders (matched by stem) or two globs (one ``*``);
    name "" for a single pair (its outputs go straight into the output folder).

    Raises:
        DataError: positional images and globs together, one glob alone, neither, a missing image, a
            left image without its right one, no image at all.
    """
    from ninet.data.folder import glob_by_key, images_by_stem

    if left_glob or right_glob:
        if left is not None or right is not None:
            raise DataError(f"{left or right}: give LEFT RIGHT or --left GLOB --right GLOB, not both")
        if not (left_glob and right_glob):
            raise DataError(f"--{'left' if left_glob else 'right'} {left_glob or right_glob}: give both --left GLOB and --right GLOB")
        lefts, rights = glob_by_key(left_glob), glob_by_key(right_glob)
    elif left is None or right is None:
        raise DataError("give LEFT and RIGHT (two images or two folders), or --left GLOB --right GLOB")
    elif left.is_dir() and right.is_dir():
        lefts, rights = images_by_stem(left), images_by_stem(right)
    else:
        for path in (left, right):
            if not path.exists():
                raise DataError(f"{path}: no such file")
            if path.is_dir():
                raise DataError(f"{path}: a folder, but {right if path == left else left} is a file (give two images or two folders)")
        return [("", left, right)]
    missing = sorted(set(lefts) - set(rights))
    if missing:
        unmatched = f"{len(missing)} left image{'s' if len(missing) != 1 else ''} unmatched"
        raise DataError(f"{lefts[missing[0]]}: no matching right image ({unmatched})")
    if not lefts:
        raise DataError(f"{left_glob or left}: no images found")
    return [(key, lefts[key], rights[key]) for key in lefts]


def check_output_folder(out: Path, names: list[str] = ()) -> None:
    """Refuse, before anything is computed, an output folder that cannot take the outputs.

    Nothing is created: the nearest existing folder above ``out`` gets a probe (a temporary folder
    made and removed at once), so a read-only or permission-denied place is found now, not after the
    network ran.

    Args:
        out: the folder the outputs go to (it may not exist yet).
        names: sub-folders of ``out`` a batch writes (one per pair).

    Raises:
        DataError: one line naming the path: a file where the folder should be (``-o FILE``), a file
            above it, or a place where nothing can be created (with the system's reason).
    """
    for path in (out, *(out / name for name in names if name)):
        if path.exists() and not path.is_dir():
            raise DataError(f"{path}: exists and is not a folder (-o takes a folder: infer writes disp.npy, … into it)")
    _probe(out)


def _probe(out: Path) -> None:
    """Create and remove a temporary folder in the nearest existing folder at or above ``out``."""
    parent = out
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise DataError(f"{out}: cannot create the output folder, {parent} is a file")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".ninet-probe-", dir=parent))
    except OSError as exc:
        raise DataError(f"{out}: cannot write the outputs here ({exc.strerror or exc} in {parent})") from None


@dataclass
class BatchResult:
    """What :func:`infer_pairs` did.

    Attributes:
        written: file names written into each output folder (those of the last pair written).
        seconds: network seconds of each pair written.
        size: (H, W) of the last pair written, None if none was.
        failures: one line per pair that failed, each naming the file and the problem.
    """

    written: list[str] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    size: tuple[int, int] | None = None
    failures: list[str] = field(default_factory=list)


def infer_pairs(predictor: Predictor, pairs: list[tuple[str, Path, Path]], out: Path,
                note: Callable[[str], None] | None = None, done: Callable[[], None] | None = None) -> BatchResult:  # fmt: skip
    """Predict every pair and write its prediction folder (``out``, or ``out/<name>`` in a batch).

    A pair that fails (an unreadable image, views of different sizes, a pair too large for the
    memory) is listed in :attr:`BatchResult.failures` and the batch goes on; a single pair raises.

    Args:
        predictor: any :class:`Predictor`; one with a ``plan(H, W)`` (the network) tiles large pairs.
        pairs: :func:`find_pairs`'s list.
        out: the output folder, checked first with :func:`check_output_folder`.
        note: called with a line worth telling (how a large pair is tiled), once per distinct line.
        done: called after each pair, written or failed.

    Raises:
        DataError (or another :class:`~ninet.errors.NinetError`): the output folder, or the single pair.
    """
    from ninet.io import read_image
    from ninet.io.prediction import write_prediction
    from ninet.viz import prediction_pictures

    check_output_folder(out, [name for name, _, _ in pairs])
    result, told = BatchResult(), set()
    for name, left_path, right_path in pairs:
        try:
            left, right = read_image(left_path), read_image(right_path)
            if left.shape != right.shape:
                raise DataError(f"{right_path}: {right.shape[1]}×{right.shape[0]}, but the left view {left_path} is"
                                f" {left.shape[1]}×{left.shape[0]} (W×H)")  # fmt: skip
            plan = predictor.plan(*left.shape[:2]) if hasattr(predictor, "plan") else None
            if plan is not None and plan.tiled and note is not None:
                line = plan.describe()
                if line not in told:
                    told.add(line)
                    note(line)
            prediction = predictor.predict(left, right)
            written = write_prediction(out / name if name else out, prediction, pictures=prediction_pictures(prediction))
        except NinetError as exc:
            line = str(exc) if str(left_path) in str(exc) or str(right_path) in str(exc) else f"{left_path}: {exc}"
            if len(pairs) == 1:
                raise exc if line == str(exc) else DataError(line) from None
            result.failures.append(line)
        else:
            result.written, result.size = list(written), prediction.disparity.shape
            result.seconds.append(prediction.seconds)
        if done is not None:
            done()
    return result
