import io as stdio
import os

import cv2
import numpy as np
import pytest

from ninet import viz
from ninet.errors import ConfigError
from ninet.io.pfm import write_pfm
from ninet.io.prediction import Prediction, read_confidence, read_normals, read_prediction, write_prediction
from tests.io.helpers import raises_data_error


def _prediction(shape=(5, 7), normals=True, confidence=True) -> Prediction:
    rng = np.random.default_rng(0)
    disparity = rng.uniform(0.5, 60, shape).astype(np.float32)
    disparity[0, 0], disparity[0, 1], disparity[1, 0] = np.nan, -2.0, 0.0
    n = rng.normal(size=(*shape, 3)).astype(np.float32)
    n[..., 2] = np.abs(n[..., 2]) + 0.1
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    c = rng.uniform(0, 1, shape).astype(np.float32)
    return Prediction(disparity, n if normals else None, c if confidence else None, seconds=0.25)


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = stdio.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _png_bytes(rgb: np.ndarray) -> bytes:
    """What the writer wrote before io drew nothing itself: OpenCV's PNG of the BGR picture."""
    return cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()


def test_write_then_read_round_trip(tmp_path):
    prediction = _prediction()
    pictures = viz.prediction_pictures(prediction)
    written = write_prediction(tmp_path / "out", prediction, pictures=pictures)
    names = ["disp.npy", "disp.png", "disp_kitti.png", "normals.npy", "normals.png", "confidence.npy"]
    assert list(written) == names and sorted(os.listdir(tmp_path / "out")) == sorted(names)
    assert all(written[name] == tmp_path / "out" / name for name in names)
    # the bytes: np.save's for the arrays, OpenCV's PNG for the pictures
    assert (tmp_path / "out/disp.npy").read_bytes() == _npy_bytes(prediction.disparity)
    assert (tmp_path / "out/normals.npy").read_bytes() == _npy_bytes(prediction.normals)
    assert (tmp_path / "out/disp.png").read_bytes() == _png_bytes(viz.colorize_disparity(prediction.disparity))
    assert (tmp_path / "out/normals.png").read_bytes() == _png_bytes(viz.colorize_normals(prediction.normals))
    # KITTI PNG: uint16 round(256 d), 0 where d ≤ 0 or NaN
    kitti = cv2.imread(str(tmp_path / "out/disp_kitti.png"), cv2.IMREAD_UNCHANGED)
    expected = np.where(np.nan_to_num(prediction.disparity) > 0, np.round(np.nan_to_num(prediction.disparity) * 256), 0)
    assert kitti.dtype == np.uint16 and (kitti == expected).all()

    back = read_prediction(tmp_path / "out")
    for name in ("disparity", "normals", "confidence"):
        assert getattr(back, name).dtype == np.float32
        np.testing.assert_array_equal(getattr(back, name), getattr(prediction, name))  # NaN and −2 kept as stored
    assert np.isnan(back.seconds)


def test_only_what_the_prediction_has_and_nothing_else_touched(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    written = write_prediction(tmp_path, _prediction(normals=False, confidence=False))
    assert list(written) == ["disp.npy", "disp_kitti.png"]  # no pictures given: none drawn
    assert sorted(os.listdir(tmp_path)) == ["disp.npy", "disp_kitti.png", "notes.txt"]
    back = read_prediction(tmp_path)
    assert back.normals is None and back.confidence is None and back.disparity.shape == (5, 7)


@pytest.mark.parametrize("name", ["../disp.png", "sub/disp.png", "disp.jpg"])
def test_picture_names_are_plain_png_names(tmp_path, name):
    with pytest.raises(ConfigError, match="plain"):
        write_prediction(tmp_path, _prediction(), pictures={name: np.zeros((5, 7, 3), np.uint8)})
    assert os.listdir(tmp_path) == []


def _refused(folder, name) -> str:
    """read_prediction(folder)'s one-line DataError, which must start with the file ``name`` in it."""
    return raises_data_error(lambda _: read_prediction(folder), folder / name)


@pytest.fixture
def folder(tmp_path):
    write_prediction(tmp_path / "out", _prediction())
    return tmp_path / "out"


@pytest.mark.parametrize(
    "name, array, words",
    [
        ("disp.npy", np.zeros((5, 7), np.int32), "expected a 2-D float disparity array, got dtype int32"),
        ("disp.npy", np.zeros((5, 7, 1), np.float32), "2-D float disparity array (H, W), got shape (5, 7, 1)"),
        ("normals.npy", np.zeros((5, 7, 2), np.float32), "normals array (H, W, 3), got shape (5, 7, 2)"),
        ("normals.npy", np.zeros((5, 7), np.float32), "normals array (H, W, 3), got shape (5, 7)"),
        ("confidence.npy", np.array([[None, 1.0]], dtype=object), "float confidence array, got dtype object"),
        ("confidence.npy", np.zeros((5, 7), [("a", "<f4")]), "float confidence array, got dtype"),
        ("normals.npy", np.zeros((5, 6, 3), np.float32), "6×5 but disp.npy beside it is 7×5 (W×H"),
        ("confidence.npy", np.zeros((4, 7), np.float32), "7×4 but disp.npy beside it is 7×5 (W×H"),
    ],
)
def test_header_checks_name_the_file(folder, name, array, words):
    np.save(folder / name, array, allow_pickle=True)
    assert words in _refused(folder, name)


def test_truncated_and_hostile_files(folder):
    path = folder / "confidence.npy"
    path.write_bytes(path.read_bytes()[:-8])
    assert "truncated .npy" in _refused(folder, "confidence.npy")
    header = b"{'descr': '<f4', 'fortran_order': False, 'shape': (300000, 700000, 3), }".ljust(118) + b"\n"
    (folder / "normals.npy").write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + b"\0" * 64)
    message = _refused(folder, "normals.npy")  # refused from the header, before allocating 2.5 TB
    assert "header declares shape (300000, 700000, 3) float32" in message
    (folder / "disp.npy").write_text("version https://git-lfs.github.com/spec/v1\noid sha256:0\n")
    assert "Git LFS pointer" in _refused(folder, "disp.npy")


def test_not_a_prediction_folder(tmp_path):
    assert "no such prediction folder" in raises_data_error(read_prediction, tmp_path / "nope")
    assert "no disp.npy" in raises_data_error(read_prediction, tmp_path)
    (tmp_path / "file").write_text("x")
    assert "not a folder" in raises_data_error(read_prediction, tmp_path / "file")


def test_single_maps_from_npy_and_pfm(tmp_path):
    prediction = _prediction()
    write_pfm(tmp_path / "n.pfm", prediction.normals)
    write_pfm(tmp_path / "c.pfm", prediction.confidence)
    np.save(tmp_path / "n.npy", prediction.normals.astype(np.float64))
    np.testing.assert_array_equal(read_normals(tmp_path / "n.pfm"), prediction.normals)
    np.testing.assert_array_equal(read_normals(tmp_path / "n.npy"), prediction.normals)
    np.testing.assert_array_equal(read_confidence(tmp_path / "c.pfm"), prediction.confidence)
    assert "confidence array (H, W), got shape (5, 7, 3)" in raises_data_error(read_confidence, tmp_path / "n.pfm")
    assert "normals array (H, W, 3), got shape (5, 7)" in raises_data_error(read_normals, tmp_path / "c.pfm")
    (tmp_path / "n.tiff").write_bytes(b"\0" * 8)
    assert "supported: .npy, .pfm" in raises_data_error(read_normals, tmp_path / "n.tiff")
