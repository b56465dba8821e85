"""The optional atheris entry point: usable without atheris installed (it says how to get it)."""

import importlib.util

import pytest

from tests.fuzz.atheris_entry import main


def test_an_unknown_type_prints_the_known_ones(capsys):
    assert main(["atheris_entry", "jpeg2000"]) == 2
    assert "pfm" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("atheris") is not None, reason="atheris is installed here")
def test_without_atheris_it_says_how_to_install_it_and_exits_2(capsys):
    assert main(["atheris_entry", "pfm"]) == 2
    assert "pip install atheris" in capsys.readouterr().err
