"""Hostile checkpoints: no unpickling anywhere in the package, a pickle with a payload refused by
every command that takes a checkpoint before a byte of it is unpickled, and malformed safetensors
files refused with a message that names the file and the problem."""

from __future__ import annotations

import ast
import builtins
import json
import pickle
import re
import struct
from pathlib import Path

import pytest
import torch

import ninet
from ninet.errors import CheckpointError
from ninet_cli.main import main
from tests.conftest import ROOT

# --- (a) the package never deserialises pickles ---------------------------------------------------

#: ``(path relative to the repository, function)`` allowed to deserialise pickles, after review.
#: Empty: ninet reads safetensors, JSON, PFM/PNG/.npy (allow_pickle=False) and nothing else.
AUDITED: frozenset[tuple[str, str]] = frozenset()
_PICKLE_MODULES = {"pickle", "_pickle", "cPickle", "dill", "cloudpickle", "joblib", "shelve", "marshal", "pickletools"}
#: call targets that unpickle (or may: torch.load with weights_only=False, numpy.load with allow_pickle)
_UNPICKLING_CALLS = {"torch.load", "torch.jit.load", "torch.serialization.load", "pd.read_pickle", "pandas.read_pickle"}
#: raw-text patterns, which also catch code held in strings (e.g. a child process's script)
_TEXT_PATTERNS = [
    (re.compile(r"\btorch\.(?:jit\.)?load\s*\("), "torch.load"),
    (re.compile(r"\b(?:c?pickle|dill|cloudpickle|joblib)\.(?:loads?|Unpickler)\b"), "pickle.load"),
    (
        re.compile(r"^\s*(?:import|from)\s+(?:c?pickle|_pickle|dill|cloudpickle|joblib|shelve)\b", re.MULTILINE),
        "import pickle",
    ),
    (re.compile(r"allow_pickle\s*=\s*True"), "allow_pickle=True"),
    (re.compile(r"weights_only\s*=\s*False"), "weights_only=False"),
]


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return "?"


class _Finder(ast.NodeVisitor):
    """Every pickle-capable load in a module, with the function it sits in."""

    def __init__(self):
        self.found: list[tuple[int, str, str]] = []
        self.functions = ["<module>"]

    def _function(self, node):
        self.functions.append(node.name)
        self.generic_visit(node)
        self.functions.pop()

    visit_FunctionDef = visit_AsyncFunctionDef = _function

    def _add(self, node: ast.AST, what: str) -> None:
        self.found.append((node.lineno, self.functions[-1], what))

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            if alias.name.split(".")[0] in _PICKLE_MODULES:
                self._add(node, f"import {alias.name}")

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if (node.module or "").split(".")[0] in _PICKLE_MODULES:
            self._add(node, f"from {node.module} import …")

    def visit_Call(self, node: ast.Call) -> None:
        name = _dotted(node.func)
        keywords = {k.arg: k.value for k in node.keywords}
        if name in _UNPICKLING_CALLS or name.split(".")[0] in _PICKLE_MODULES:
            self._add(node, name)
        elif name in ("np.load", "numpy.load"):
            flag = keywords.get("allow_pickle")
            if not (isinstance(flag, ast.Constant) and flag.value is False):
                self._add(node, f"{name} without allow_pickle=False")
        elif (
            name in ("__import__", "importlib.import_module")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and str(node.args[0].value).split(".")[0] in _PICKLE_MODULES
        ):
            self._add(node, f"{name}({node.args[0].value!r})")
        self.generic_visit(node)


def _call_text(source: str, opening: int) -> str:
    """The text of a call from its ``(`` to the matching ``)``."""
    depth = 0
    for index in range(opening, len(source)):
        depth += {"(": 1, ")": -1}.get(source[index], 0)
        if depth == 0:
            return source[opening : index + 1]
    return source[opening:]


def unpickling_sites(source: str, filename: str) -> list[tuple[int, str, str]]:
    """``(line, function, what)`` of every pickle-capable load in ``source`` (code and code in strings)."""
    finder = _Finder()
    finder.visit(ast.parse(source, filename))
    found = list(finder.found)
    for pattern, what in _TEXT_PATTERNS:
        for match in pattern.finditer(source):
            line = source.count("\n", 0, match.start()) + 1
            if not any(f[0] == line for f in found):
                found.append((line, "<text>", what))
    for match in re.finditer(r"\b(?:np|numpy)\.load\(", source):  # e.g. inside a child process's script
        line = source.count("\n", 0, match.start()) + 1
        if "allow_pickle=False" not in _call_text(source, match.end() - 1) and not any(f[0] == line for f in found):
            found.append((line, "<text>", "numpy.load without allow_pickle=False"))
    return found


def test_the_package_has_no_unpickling_outside_the_audited_functions():
    files = sorted([*(ROOT / "ninet").rglob("*.py"), *(ROOT / "ninet_cli").rglob("*.py")])
    assert len(files) > 40
    offenders = [
        f"{path.relative_to(ROOT)}:{line} in {function}: {what}"
        for path in files
        for line, function, what in unpickling_sites(path.read_text(encoding="utf-8"), str(path))
        if (str(path.relative_to(ROOT)), function) not in AUDITED
    ]
    assert not offenders, "pickle-capable loads outside the audited functions:\n" + "\n".join(offenders)


@pytest.mark.parametrize(
    "snippet, what",
    [
        ("import torch\ndef f(p):\n    return torch.load(p)\n", "torch.load"),
        ("import pickle\n", "import pickle"),
        ("from dill import loads\n", "from dill"),
        ("import numpy as np\nx = np.load('a.npy')\n", "without allow_pickle=False"),
        ("import numpy as np\nx = np.load('a.npy', allow_pickle=True)\n", "without allow_pickle=False"),
        ("m = __import__('pickle')\n", "__import__"),
        ("CHILD = 'import numpy as np; np.load(sys.argv[1])'\n", "numpy.load without allow_pickle=False"),
        ("CHILD = 'import torch; torch.load(p, weights_only=False)'\n", "torch.load"),
    ],
)
def test_the_audit_finds_each_kind_of_unpickling(snippet, what):
    sites = unpickling_sites(snippet, "snippet.py")
    assert any(what in site[2] for site in sites), sites


def test_the_audit_accepts_safe_loads():
    safe = "import numpy as np\nx = np.load('a.npy', allow_pickle=False)\n'''torch.load is never called'''\n# pickle files are refused\n"
    assert unpickling_sites(safe, "safe.py") == []


# --- (b) a pickle with a payload is refused before it is unpickled --------------------------------


class _Payload:
    """Unpickling this creates ``marker`` (``open(marker, "w")``): proof that a pickle ran."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return builtins.open, (self.marker, "w")


def _hostile(folder: Path, kind: str) -> tuple[Path, Path]:
    """A ``.pt`` file (raw pickle of protocol 0/2/5, or torch.save's zip) whose unpickling creates a marker."""
    marker = folder / f"PWNED-{kind}"
    path = folder / f"evil-{kind}.pt"
    if kind == "torch-zip":
        torch.save({"state_dict": _Payload(marker)}, path)
    else:
        path.write_bytes(pickle.dumps({"state_dict": _Payload(marker)}, protocol=int(kind.removeprefix("protocol-"))))
    return path, marker


KINDS = ["protocol-0", "protocol-2", "protocol-5", "torch-zip"]


@pytest.mark.parametrize("kind", KINDS)
def test_the_payload_is_live(tmp_path, kind):
    """The payload does create its marker when unpickled (what the commands below must never do)."""
    path, marker = _hostile(tmp_path, kind)
    if kind == "torch-zip":
        torch.load(path, weights_only=False)
    else:
        pickle.loads(path.read_bytes())
    assert marker.exists()


def _run_folder(folder: Path, evil: Path) -> Path:
    """A run folder whose checkpoint and training state are the hostile pickle."""
    from ninet.train.config import TrainConfig

    run = folder / "run"
    TrainConfig(
        model=ninet.get_config("baseline", width=0.125),
        data="synth:2@64x128",
        crop=(64, 128),
        batch_size=1,
        steps=1,
        precision="fp32",
        device="cpu",
    ).save(run / "config.json")
    for name in ("last.safetensors", "last.train.safetensors", "best.safetensors"):
        (run / name).write_bytes(evil.read_bytes())
    return run


COMMANDS = {
    "info": lambda evil, folder: ["info", str(evil)],
    "infer": lambda evil, folder: [
        "infer",
        str(folder / "l.png"),
        str(folder / "r.png"),
        "-o",
        str(folder / "out"),
        "--checkpoint",
        str(evil),
        "--device",
        "cpu",
    ],
    "eval": lambda evil, folder: ["eval", "synth:2@64x128", "--checkpoint", str(evil), "--device", "cpu"],
    "finetune": lambda evil, folder: [
        "finetune",
        "--from",
        str(evil),
        "--kitti2015",
        str(folder / "kitti2015"),
        "--out",
        str(folder / "runs"),
        "--device",
        "cpu",
    ],
    "train --init": lambda evil, folder: [
        "train",
        "--init",
        str(evil),
        "--variant",
        "baseline",
        "--data",
        "synth:2@64x128",
        "--crop",
        "64x128",
        "--steps",
        "1",
        "--out",
        str(folder / "runs"),
    ],
    "train --resume": lambda evil, folder: ["train", "--resume", str(_run_folder(folder, evil))],
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_pickle_checkpoint_is_refused_before_unpickling(tmp_path, capsys, command, kind):
    evil, marker = _hostile(tmp_path, kind)
    for name in ("l.png", "r.png"):
        ninet.io.write_image(tmp_path / name, torch.randint(0, 255, (32, 64, 3), dtype=torch.uint8).numpy())
    code = main(COMMANDS[command](evil, tmp_path))
    err = capsys.readouterr().err
    lines = err.splitlines()  # exactly one line: no blank line left by a progress bar either
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    named = tmp_path / "run" / "last.train.safetensors" if command == "train --resume" else evil
    assert (
        "pickle / torch.save file, refused: unpickling can run arbitrary code" in lines[0] and str(named) in lines[0]
    ), lines[0]
    assert not marker.exists()


# --- (c) malformed safetensors, built by hand -----------------------------------------------------


def _safetensors(header: dict, data: bytes, declared: int | None = None) -> bytes:
    """8-byte little-endian header length + JSON header + data."""
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text) if declared is None else declared) + text + data


F32 = lambda shape, begin, end: {"dtype": "F32", "shape": shape, "data_offsets": [begin, end]}
MALFORMED = {
    "overlapping offsets": (
        _safetensors({"a": F32([4], 0, 16), "b": F32([4], 8, 24)}, bytes(24)),
        ["'a' and 'b' overlap"],
    ),
    "header larger than the file": (
        _safetensors({"a": F32([4], 0, 16)}, bytes(16), declared=10**6),
        ["header length", "(1000000 bytes) is larger than the file"],
    ),
    "huge header length": (
        _safetensors({"a": F32([4], 0, 16)}, bytes(16), declared=2**63),
        ["is larger than the file"],
    ),
    "trailing bytes": (_safetensors({"a": F32([4], 0, 16)}, bytes(20)), ["4 trailing bytes after the last tensor"]),
    "truncated data": (_safetensors({"a": F32([8], 0, 32)}, bytes(16)), ["truncated", "need 32 bytes", "only 16"]),
    "shape inconsistent with the byte range": (
        _safetensors({"a": F32([5], 0, 16)}, bytes(16)),
        ["shape [5] need 20 bytes", "span 16"],
    ),
    "dtype inconsistent with the byte range": (
        _safetensors({"a": {"dtype": "F64", "shape": [4], "data_offsets": [0, 16]}}, bytes(16)),
        ["dtype F64", "need 32 bytes", "span 16"],
    ),
    "gap between tensors": (
        _safetensors({"a": F32([2], 0, 8), "b": F32([2], 16, 24)}, bytes(24)),
        ["8 unused bytes before tensor 'b'"],
    ),
    "unknown dtype": (
        _safetensors({"a": {"dtype": "Q9", "shape": [1], "data_offsets": [0, 1]}}, bytes(1)),
        ["dtype 'Q9' is not one ninet reads"],
    ),
    "negative shape": (_safetensors({"a": F32([-4], 0, 16)}, bytes(16)), ["shape [-4] is not a list"]),
    "header not JSON": (struct.pack("<Q", 8) + b"{{{{{{{{" + bytes(8), ["the header is not valid JSON"]),
    "duplicate tensor names": (
        struct.pack("<Q", 124)
        + (
            b'{"a": ' + json.dumps(F32([1], 0, 4)).encode() + b', "a": ' + json.dumps(F32([1], 0, 4)).encode() + b"}"
        ).ljust(124)
        + bytes(4),
        ["duplicate key 'a'"],
    ),
    "metadata not strings": (
        _safetensors({"__metadata__": {"ninet": 5}, "a": F32([1], 0, 4)}, bytes(4)),
        ["__metadata__ must map strings to strings"],
    ),
    "Git LFS pointer": (
        b"version https://git-lfs.github.com/spec/v1\noid sha256:" + b"0" * 64 + b"\nsize 1311752\n",
        ["Git LFS pointer, not the weights", "git lfs pull"],
    ),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_safetensors_file_is_refused_with_a_specific_message(tmp_path, capsys, case):
    content, words = MALFORMED[case]
    path = tmp_path / "model.safetensors"
    path.write_bytes(content)
    with pytest.raises(CheckpointError) as info:
        ninet.load_checkpoint(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and all(w in message for w in words), message
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and words[0] in err[0]


def _tiny(variant: str = "baseline") -> torch.nn.Module:
    return ninet.create_model(variant, width=0.125, max_disp=32)


def test_weights_of_the_wrong_shape_for_the_variant_are_refused(tmp_path, capsys):
    from safetensors.torch import save_file

    model = _tiny()
    good = ninet.save_checkpoint(tmp_path / "good.safetensors", model)
    header = json.loads(good.read_bytes()[8 : 8 + int.from_bytes(good.read_bytes()[:8], "little")])
    tensors = {k: v.clone() for k, v in model.state_dict().items()}
    name = next(k for k, v in tensors.items() if v.ndim == 4)
    tensors[name] = torch.zeros(*tensors[name].shape[:-1], tensors[name].shape[-1] + 2)
    bad = tmp_path / "bad.safetensors"
    save_file(tensors, str(bad), metadata=header["__metadata__"])
    with pytest.raises(
        CheckpointError, match=r"weights do not fit variant 'baseline': 1 shape-mismatched keys"
    ) as info:
        ninet.load_checkpoint(bad)
    assert str(bad) in str(info.value) and name in str(info.value)
    argv = [
        "infer",
        str(tmp_path / "l.png"),
        str(tmp_path / "r.png"),
        "--checkpoint",
        str(bad),
        "-o",
        str(tmp_path / "o"),
    ]
    for side in ("l.png", "r.png"):
        ninet.io.write_image(tmp_path / side, torch.zeros(32, 64, 3, dtype=torch.uint8).numpy())
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "shape-mismatched" in err[0] and str(bad) in err[0]


def test_a_checkpoint_whose_header_length_looks_like_a_pickle_still_loads(tmp_path):
    """640 = b"\\x80\\x02…" (a protocol-2 pickle's first bytes): a valid file must not be refused as one."""
    path = ninet.save_checkpoint(tmp_path / "m.safetensors", _tiny())
    raw = path.read_bytes()
    length = int.from_bytes(raw[:8], "little")
    target = next(n for n in range(length, length + 2**17) if n % 65536 == 640)  # header padded with spaces
    path.write_bytes(struct.pack("<Q", target) + raw[8 : 8 + length] + b" " * (target - length) + raw[8 + length :])
    assert path.read_bytes()[:2] == b"\x80\x02"
    _, meta = ninet.load_checkpoint(path)
    assert meta["variant"] == "baseline"
