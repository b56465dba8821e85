"""A subset of the mutants through the CLI: where the library refuses a file, ``ninet`` exits 2 with
one stderr line naming it and no traceback; where the library accepts it, the command succeeds."""

from __future__ import annotations

import shutil
from itertools import count
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ninet.errors import NinetError
from ninet_cli.main import main
from tests.fuzz import seeds
from tests.fuzz.harness import OUTCOMES, write
from tests.fuzz.targets import TARGETS, read_image
from tests.fuzz.trees import trees, write_tree

SETTINGS = settings(
    max_examples=40,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
_names = count()


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-cli")


@pytest.fixture(scope="module")
def checkpoint(folder):
    path = folder / "tiny.safetensors"
    path.write_bytes(dict(seeds.checkpoint_seeds())["checkpoint-fp32"])
    return path


def library_refuses(read, path: Path) -> bool:
    try:
        read(path)
    except NinetError:
        return True
    return False


def assert_cli(argv: list[str], capsys, refused: bool, named: Path) -> None:
    OUTCOMES[f"cli: ninet {argv[0]}{' ' + argv[1] if argv[0] == 'data' else ''}"]["mutated file"][
        "error" if refused else "valid"
    ] += 1
    code = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if refused:  # exactly one line: no blank line left by a progress bar either
        lines = captured.err.splitlines()
        assert code == 2 and len(lines) == 1 and captured.err.endswith("\n") and str(named) in lines[0], (
            code,
            captured.err,
        )
    else:
        assert code == 0, captured.err


def _checkpoint_read(path: Path):
    from ninet.checkpoint import read_metadata, read_tensors

    return read_metadata(path), read_tensors(path)


@SETTINGS
@given(mutant=TARGETS["checkpoint"].mutants())
def test_info_on_a_mutated_checkpoint(mutant, folder, capsys):
    path = folder / f"ckpt-{next(_names)}.safetensors"
    write(mutant, path)
    try:
        refused = library_refuses(_checkpoint_read, path)
        capsys.readouterr()
        assert_cli(["info", str(path), "--json"], capsys, refused, path)
    finally:
        shutil.rmtree(path) if path.is_dir() else path.unlink()


#: image seeds small enough to run the network on for every accepted mutant
SMALL_IMAGES = ["png-rgb", "png-grey", "png-rgba", "png-16bit", "jpeg", "ppm", "pgm"]


@SETTINGS
@given(data=st.data())
def test_infer_with_a_mutated_left_image(data, folder, checkpoint, capsys):
    label = data.draw(st.sampled_from(SMALL_IMAGES), label="seed")
    seed = dict(seeds.image_seeds())[label]
    mutant = data.draw(TARGETS["image"].mutants_of(seed), label="mutant")
    pair = folder / f"pair-{next(_names)}"
    pair.mkdir()
    left, right = pair / "left.png", pair / "right.png"
    write(mutant, left)
    right.write_bytes(seed)
    try:
        refused, named = library_refuses(read_image, left), left
        if not refused and read_image(left).shape != read_image(right).shape:
            refused, named = True, right  # the CLI says the two views differ in size, naming the right view
        capsys.readouterr()
        argv = [
            "infer",
            str(left),
            str(right),
            "-o",
            str(pair / "out"),
            "--checkpoint",
            str(checkpoint),
            "--device",
            "cpu",
            "--precision",
            "fp32",
        ]
        assert_cli(argv, capsys, refused, named)
    finally:
        shutil.rmtree(pair)


@SETTINGS
@given(data=st.data())
def test_data_check_with_a_mutated_calib(data, folder, capsys):
    from ninet.io import read_middlebury_calib

    kind, files = trees()["middlebury2014"]
    relative = "trainingQ/Scene/calib.txt"
    mutant = data.draw(TARGETS["middlebury-calib"].mutants(), label="calib")
    root = folder / f"middlebury-{next(_names)}"
    write_tree(root, files, relative, mutant)
    try:
        refused = library_refuses(read_middlebury_calib, root / relative)
        capsys.readouterr()
        assert_cli(["data", "check", f"{kind}:{root}", "--json"], capsys, refused, root / relative)
    finally:
        shutil.rmtree(root)
