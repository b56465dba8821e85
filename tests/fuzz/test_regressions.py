"""The inputs the fuzzers found that broke a reader, kept as plain tests (each failed before its fix)."""

from __future__ import annotations

import io
import json
import struct
import time
import zlib

import numpy as np
import pytest

import ninet
from ninet.errors import CheckpointError, ConfigError, DataError
from tests.fuzz import seeds
from tests.fuzz.harness import measure


def _set_jpeg_size(data: bytes, height: int, width: int) -> bytes:
    at = 2
    while data[at + 1] not in (0xC0, 0xC1, 0xC2):
        at += 2 + int.from_bytes(data[at + 2 : at + 4], "big")
    return data[: at + 5] + struct.pack(">HH", height, width) + data[at + 9 :]


def _set_png_size(data: bytes, width: int, height: int) -> bytes:
    chunk = b"IHDR" + struct.pack(">II", width, height) + data[24:29]
    return data[:12] + chunk + struct.pack(">I", zlib.crc32(chunk)) + data[33:]


def _refused_quickly(read, path, *words) -> str:
    _, error, seconds, peak = measure(lambda: read(path))
    assert isinstance(error, DataError) and seconds < 1 and peak < 2**20, (error, seconds, peak)
    message = str(error)
    assert message.startswith(f"{path}: ") and all(w in message for w in words), message
    return message


@pytest.mark.parametrize("height, width", [(30000, 30000), (8192, 4096), (600, 900)])
def test_a_jpeg_declaring_more_pixels_than_it_holds_is_refused_before_it_is_filled_with_grey(tmp_path, height, width):
    """Was: a 30000×30000 SOF on a 3 KB JPEG decoded for 21 s into 5 GB of grey (libjpeg fills missing data)."""
    path = tmp_path / "x.jpg"
    path.write_bytes(_set_jpeg_size(dict(seeds.image_seeds())["jpeg"], height, width))
    _refused_quickly(ninet.io.read_image, path, "a JPEG image that is truncated or corrupt", f"{width}×{height}")


def test_a_png_declaring_more_rows_than_deflate_can_hold_is_refused_from_its_header(tmp_path):
    path = tmp_path / "x.png"
    path.write_bytes(_set_png_size(dict(seeds.image_seeds())["png-rgb"], 2**31 - 1, 2**31 - 1))
    _refused_quickly(ninet.io.read_kitti_disparity, path, "needs at least", "1032:1")


def test_decoder_noise_stays_off_stderr_and_lands_in_the_message(tmp_path, capfd):
    """Was: libpng printed "libpng error: …" on stderr beside the DataError: two lines from the CLI."""
    path = tmp_path / "x.png"
    path.write_bytes(_set_png_size(dict(seeds.image_seeds())["png-rgb"], 300, 300))
    message = _refused_quickly(ninet.io.read_image, path, "truncated or corrupt", "; libpng: ")
    assert capfd.readouterr().err == "" and "\n" not in message


def test_a_ppm_shorter_than_its_header_declares_says_how_short(tmp_path):
    path = tmp_path / "x.ppm"
    path.write_bytes(b"P6\n# a comment\n384 288\n255\n" + bytes(100))
    _refused_quickly(ninet.io.read_image, path, "a PPM image that is truncated or corrupt", "384×288", "a binary PNM")


@pytest.mark.parametrize("cut", range(16, 24))
def test_data_check_of_a_png_cut_inside_its_size_field(tmp_path, cut):
    """Was: struct.error from ``image_size`` (16–23 bytes: IHDR present, width/height cut)."""
    from ninet.data.check import image_size

    path = tmp_path / "a.png"
    path.write_bytes(dict(seeds.image_seeds())["png-rgb"][:cut])
    with pytest.raises(DataError, match="cannot decode"):
        image_size(path)


RECORD = "max_disp = 64\n[modules]\nnormal_branch = true\nattention = true\ndynamic_filtering = true\npropagation = 'none'\n"


@pytest.mark.parametrize(
    "text, words",
    [
        ("x = " + "[" * 600 + "]" * 600, "nested more than 32 deep"),
        ("x = " + "{a=" * 600 + "1" + "}" * 600, "nested more than 32 deep"),
        ("max_disp = " + "9" * 5000, "Exceeds the limit (4300 digits)"),
        (RECORD.replace("max_disp = 64", "max_disp = 1048576"), "max_disp must be a positive multiple of 8 up to 2048"),
        (
            RECORD.replace("max_disp = 64", "max_disp = 64\naffinity_eps = nan"),
            "affinity_eps must be a positive finite number",
        ),
    ],
)
def test_variant_records_that_broke_the_parser_or_the_model(tmp_path, text, words):
    """Was: RecursionError / ValueError out of tomllib, and configs that built a network of absurd size."""
    from ninet.registry import read_variant

    path = tmp_path / "v.toml"
    path.write_text(text)
    start = time.perf_counter()
    with pytest.raises(ConfigError) as info:
        read_variant(path)
    assert time.perf_counter() - start < 1 and str(path) in str(info.value) and words in str(info.value)


@pytest.mark.parametrize(
    "content, words",
    [
        (b"{not json", "not a JSON scale table"),
        (b"[1, 2]", "expected a JSON object of scenes, got a list"),
        (b'{"tsukuba": {"gt": {"d.pgm": 16}}}', 'needs "left" and "right"'),
        (b'{"tsukuba": {"left": "a.ppm", "right": "b.ppm", "gt": {"d.pgm": 0}}}', "must be positive, got 0"),
        (b'{"tsukuba": {"left": "a.ppm", "right": "b.ppm", "gt": []}}', '"gt" must map'),
        (b"\xff\xfe\x00garbage", "not a JSON scale table"),
    ],
)
def test_a_bad_scales_json_names_itself(tmp_path, content, words):
    """Was: JSONDecodeError, AttributeError, KeyError, StopIteration or ValueError out of the Middlebury scan."""
    from ninet.data.spec import open_dataset

    (tmp_path / "tsukuba").mkdir()
    (tmp_path / "scales.json").write_bytes(content)
    with pytest.raises(DataError) as info:
        open_dataset(f"middlebury:{tmp_path}")
    assert str(tmp_path / "scales.json") in str(info.value) and words in str(info.value)


def _npz(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


@pytest.mark.parametrize(
    "content, words",
    [
        (b"PK\x03\x04" + bytes(40), "unreadable pseudo-normal cache"),
        (_npz(normals=np.zeros((4, 5, 3), np.float16), normal_weight=np.zeros((4, 5), np.float16))[:-30], "unreadable"),
        (
            _npz(normals=np.zeros((9, 9, 3), np.float16), normal_weight=np.zeros((9, 9), np.float16)),
            "the images need (4, 5, 3)",
        ),
    ],
)
def test_a_bad_pseudo_normal_cache_is_one_data_error(tmp_path, content, words):
    """Was: zipfile.BadZipFile escaping the reader; a wrong shape was only seen after loading the arrays."""
    from ninet.data.pseudo_normals import read_pseudo_normals

    path = tmp_path / "000000_10.npz"
    path.write_bytes(content)
    with pytest.raises(DataError, match=words.replace("(", r"\(").replace(")", r"\)")):
        read_pseudo_normals(path, (4, 5))


@pytest.mark.parametrize(
    "replace, words",
    [
        (("doffs=10", "doffs=nan"), "doffs is not a finite number"),
        (("width=640", "width=0"), "width must be a positive integer"),
        (("700 0 320", "inf 0 320"), "cam0 has a non-finite entry"),
        (("height=480", "height=1e30"), "up to 100000"),
    ],
)
def test_calibration_numbers_that_cannot_describe_a_camera(tmp_path, replace, words):
    path = tmp_path / "calib.txt"
    path.write_bytes(seeds.MIDDLEBURY_MINIMAL.replace(*(s.encode() for s in replace)))
    with pytest.raises(DataError, match=words):
        ninet.io.read_middlebury_calib(path)


def _with_metadata(tmp_path, **changes):
    """A tiny real checkpoint whose ninet metadata has ``changes`` applied."""
    from safetensors.torch import save_file

    from ninet.checkpoint import read_tensors

    source = tmp_path / "source.safetensors"
    source.write_bytes(dict(seeds.checkpoint_seeds())["checkpoint-fp32"])
    meta = {**ninet.read_metadata(source), **changes}
    meta = {k: v for k, v in meta.items() if v is not None}
    path = tmp_path / "changed.safetensors"
    save_file(read_tensors(source), str(path), metadata={"ninet": json.dumps(meta)})
    return path


def test_metadata_fields_of_the_wrong_type_are_checkpoint_errors(tmp_path):
    """Was: TypeError ('>' between str and int) from read_metadata."""
    with pytest.raises(CheckpointError, match="format_version that is not an integer"):
        ninet.read_metadata(_with_metadata(tmp_path, format_version="1"))
    with pytest.raises(CheckpointError, match="'versions' is not a JSON object"):
        ninet.read_metadata(_with_metadata(tmp_path, versions=["torch"]))


def test_a_checkpoint_config_of_absurd_size_is_refused_before_the_model_is_built(tmp_path):
    """Was: RuntimeError from the allocator (max_disp 2**40 asks for terabytes of weights)."""
    path = _with_metadata(tmp_path, config={**seeds_config(), "max_disp": 2**40})
    with pytest.raises(CheckpointError, match="max_disp must be a positive multiple of 8 up to 2048"):
        ninet.load_checkpoint(path)


def seeds_config() -> dict:
    variant, width, max_disp = seeds.TINY_MODEL
    return ninet.get_config(variant, width=width, max_disp=max_disp).to_dict()


def test_info_of_a_checkpoint_without_versions(tmp_path, capsys):
    """Was: KeyError 'versions' from ``ninet info`` (the table assumed the field)."""
    from ninet_cli.main import main

    assert main(["info", str(_with_metadata(tmp_path, versions=None))]) == 0
    assert "variant" in capsys.readouterr().out


def test_a_training_state_skeleton_nested_too_deeply(tmp_path):
    """Was: RecursionError out of load_training_state."""
    from safetensors.torch import save_file

    from ninet.train.state import STATE_KEY, load_training_state

    path = tmp_path / "state.safetensors"
    save_file({}, str(path), metadata={STATE_KEY: "[" * 100_000 + "]" * 100_000})
    with pytest.raises(CheckpointError, match="corrupt training-state skeleton"):
        load_training_state(path)


def test_read_calib_splits_lines_as_the_parsers_do(tmp_path):
    """Was: a flipped bit turning "\\n" into "\\v" before P2: read_kitti_calib saw the line (str.splitlines
    breaks at \\v), read_calib's ``^`` regex did not, so the two readers disagreed."""
    path = tmp_path / "calib.txt"
    path.write_bytes(seeds.KITTI_OBJECT_CALIB.replace(b"\nP2:", b"\x0bP2:"))
    assert ninet.io.read_calib(path).P2.shape == ninet.io.read_kitti_calib(path).P2.shape == (3, 4)


def test_a_right_view_without_its_left_view_is_reported(tmp_path):
    """Was: a left image replaced by a folder (or deleted) silently dropped the pair from ``ninet data check``."""
    from ninet.data.check import check_dataset

    for side in ("left", "right"):
        for name in ("a", "b"):
            ninet.io.write_image(tmp_path / "frames" / side / f"{name}.png", seeds.picture(8, 8, 0))
    (tmp_path / "frames/left/b.png").unlink()
    (tmp_path / "frames/left/b.png").mkdir()
    report = check_dataset(f"folder:{tmp_path}")
    assert report["pairs"] == 1 and any("missing left view" in p and "right/b.png" in p for p in report["problems"])
