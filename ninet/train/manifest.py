"""Checkpoints of a run, verified: per-step files under ``checkpoints/`` and a manifest of their sizes and sha256.

A checkpoint of step N is two files, ``checkpoints/step-000000N.safetensors`` (weights, what
``infer``/``eval`` read) and ``checkpoints/step-000000N.train.safetensors`` (the training state
that ``--resume`` reads). :meth:`CheckpointStore.commit` writes them in this order:

1. both files, each atomically (temporary file, fsync, rename);
2. ``last.safetensors`` / ``last.train.safetensors`` as links to them (what users and tools open);
3. ``manifest.json`` (atomically, last): the newest :data:`KEEP` steps with each file's size and sha256;
4. files of older steps, which the manifest no longer names, are deleted.

A process killed anywhere leaves the previous manifest, which names only complete files. A file
that was torn or bit-flipped later (a full disk, a bad copy, storage faults) fails its size or
sha256 check, and :meth:`CheckpointStore.newest` falls back to the previous checkpoint with one
note.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ninet.errors import CheckpointError

MANIFEST = "manifest.json"
FOLDER = "checkpoints"
KEEP = 2  # checkpoints named by the manifest: the newest, and one to fall back to
WEIGHTS, STATE = "weights", "state"
_LINKS = {WEIGHTS: "last.safetensors", STATE: "last.train.safetensors"}


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """The hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class Checkpoint:
    """One verified checkpoint: its step and the paths of its weights and training state."""

    step: int
    weights: Path
    state: Path


def _link_or_copy(source: Path, alias: Path) -> None:
    """Point ``alias`` at ``source``'s bytes atomically: a hard link renamed over it (a copy where links fail)."""
    tmp = alias.with_name(f".{alias.name}.{os.getpid()}.link.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(source, tmp)
    except OSError:
        import shutil

        shutil.copyfile(source, tmp)
    os.replace(tmp, alias)


class CheckpointStore:
    """The checkpoints of the run folder ``root`` (only the writing rank commits).

    Args:
        root: the run folder.
        keep: how many checkpoints the manifest names (≥ 1; 2 keeps one to fall back to).
    """

    def __init__(self, root: Path, keep: int = KEEP):
        if keep < 1:
            raise ValueError("keep must be at least 1")
        self.root, self.keep = Path(root), keep
        self.folder = self.root / FOLDER

    def paths(self, step: int) -> dict[str, Path]:
        stem = f"step-{step:08d}"
        return {WEIGHTS: self.folder / f"{stem}.safetensors", STATE: self.folder / f"{stem}.train.safetensors"}

    # ------------------------------------------------------------------------------ writing
    def commit(self, step: int, write_weights: Callable[[Path], Any], write_state: Callable[[Path], Any]) -> Checkpoint:
        """Write step ``step``'s files (each ``write_*(path)`` writes one atomically), then the links, then the manifest."""
        from ninet.io.files import write_bytes

        paths = self.paths(step)
        try:
            previous = self._manifest_entries()
        except CheckpointError:  # damaged (the resume said so): this commit writes a fresh one
            previous = []
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            write_weights(paths[WEIGHTS])
            write_state(paths[STATE])
            files = {role: {"file": f"{FOLDER}/{p.name}", "size": p.stat().st_size, "sha256": sha256_file(p)}
                     for role, p in paths.items()}  # fmt: skip
            for role, path in paths.items():
                _link_or_copy(path, self.root / _LINKS[role])
            # only older steps stay: after a fallback from a damaged step M, M and anything after it are history
            entries = [{"step": step, "files": files}] + [e for e in previous if e["step"] < step]
            entries = sorted(entries, key=lambda e: -int(e["step"]))[: self.keep]
            write_bytes(self.root / MANIFEST, json.dumps({"format": 1, "checkpoints": entries}, indent=1).encode())
            named = {Path(f["file"]).name for e in entries for f in e["files"].values()}
            for stale in self.folder.glob("step-*.safetensors"):
                if stale.name not in named:
                    stale.unlink(missing_ok=True)
        except OSError as error:
            raise CheckpointError(f"{self.root}: cannot write the checkpoint of step {step}: {error.strerror or error}") from None
        return Checkpoint(step, paths[WEIGHTS], paths[STATE])

    # ------------------------------------------------------------------------------ reading
    def _manifest_entries(self) -> list[dict[str, Any]]:
        path = self.root / MANIFEST
        if not path.exists():
            return []
        try:
            entries = json.loads(path.read_text())["checkpoints"]
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
            raise CheckpointError(f"{path}: unreadable manifest ({type(exc).__name__})") from None
        well_formed = isinstance(entries, list) and all(
            isinstance(e, dict) and type(e.get("step")) is int and isinstance(e.get("files"), dict) for e in entries
        )
        if not well_formed:
            raise CheckpointError(f"{path}: unreadable manifest (unexpected structure)")
        return entries

    def _check(self, entry: dict[str, Any]) -> str | None:
        """None when every file of ``entry`` has its recorded size and sha256, else what is wrong."""
        for role in (WEIGHTS, STATE):
            record = entry["files"].get(role)
            if not isinstance(record, dict):
                return f"the manifest names no {role} file"
            path = self.root / str(record.get("file", ""))
            try:
                if not path.is_file():
                    return f"{path.name} is missing"
                size = path.stat().st_size
                if size != record.get("size"):
                    return f"{path.name} is {size} bytes, the manifest says {record.get('size')} (torn)"
                if sha256_file(path) != record.get("sha256"):
                    return f"{path.name} fails its sha256 check (corrupt)"
            except OSError as error:
                return f"{path.name} cannot be read ({error.strerror or error})"
        return None

    def newest(self, note: Callable[[str], None] = lambda text: None) -> Checkpoint | None:
        """The newest checkpoint whose files pass their checks; ``note`` hears one line per one skipped.

        Without a manifest (a run from before manifests, or killed before its first), the newest
        ``checkpoints/step-*`` pair or, failing that, ``last.train.safetensors`` is returned
        unverified (its safetensors header is still checked when loaded). None: no checkpoint.

        Raises:
            CheckpointError: a manifest exists but none of its checkpoints is intact.
        """
        try:
            entries = self._manifest_entries()
        except CheckpointError as error:
            note(f"{error}; using the newest checkpoint files without verification")
            entries = None
        if entries:
            problems = []
            for i, entry in enumerate(entries):
                problem = self._check(entry)
                if problem is None:
                    if problems:
                        note(f"checkpoint of step {entries[0]['step']} unusable: {problems[0]};"
                             f" falling back to step {entry['step']}")  # fmt: skip
                    files = entry["files"]
                    return Checkpoint(int(entry["step"]), self.root / files[WEIGHTS]["file"], self.root / files[STATE]["file"])
                problems.append(f"step {entry['step']}: {problem}" if i else problem)
            raise CheckpointError(f"{self.root}: no intact checkpoint ({'; '.join(problems)})")
        pairs = sorted(self.folder.glob("step-*.train.safetensors"), reverse=True)
        for state in pairs:
            weights = state.with_name(state.name.replace(".train.safetensors", ".safetensors"))
            if weights.is_file():
                return Checkpoint(int(state.name[5:13]), weights, state)
        legacy = self.root / _LINKS[STATE]
        return Checkpoint(-1, self.root / _LINKS[WEIGHTS], legacy) if legacy.is_file() else None
