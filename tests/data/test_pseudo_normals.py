import numpy as np
import pytest

from ninet.data.kitti import kitti
from ninet.data.pseudo_normals import WEIGHT_ERROR, WEIGHT_REST, WEIGHT_SPARSE, fuse_pseudo_normals


def plane(a, b, c, h=12, w=16):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return (a * xs + b * ys + c).astype(np.float32)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def test_fusion_by_hand():
    pseudo = plane(0.1, 0.0, 20.0)  # teacher: one slanted plane
    sparse = plane(0.0, 0.2, 30.0)  # ground truth: another plane, known on a block only
    valid = np.zeros_like(sparse, bool)
    valid[2:7, 3:9] = True
    fused = fuse_pseudo_normals(pseudo, np.where(valid, sparse, 0), valid)
    m = fused["sparse_mask"]
    expected_m = np.zeros_like(valid)
    expected_m[3:6, 4:8] = True  # all 8 neighbours known
    assert np.array_equal(m, expected_m)
    np.testing.assert_allclose(fused["normals"][4, 5], unit([0, -0.2, 1]), atol=1e-5)  # N_sparse on M
    np.testing.assert_allclose(fused["normals"][9, 10], unit([-0.1, 0, 1]), atol=1e-5)  # N_pseudo off M
    # |pseudo − GT| > 1 px everywhere GT is known: E_index = valid
    assert np.array_equal(fused["error_index"], valid)
    w = fused["normal_weight"]
    assert w[4, 5] == WEIGHT_SPARSE and w[2, 3] == WEIGHT_ERROR and w[9, 10] == WEIGHT_REST
    close = fuse_pseudo_normals(sparse + 0.5, np.where(valid, sparse, 0), valid)
    assert not close["error_index"].any() and close["normal_weight"][2, 3] == WEIGHT_REST


def test_bad_cache_is_one_clear_error(fixtures, tmp_path):
    from ninet.errors import DataError

    (tmp_path / "kitti2015").mkdir()
    (tmp_path / "kitti2015" / "000000_10.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError, match="000000_10.npz: unreadable pseudo-normal cache"):
        kitti(fixtures / "kitti2015", "kitti2015", "training", normals_dir=tmp_path)[0]
