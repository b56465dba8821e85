"""The pseudo-normal job (:mod:`ninet.pseudo_labels`): a teacher over KITTI, cached where the datasets read it."""

import numpy as np

from ninet.data.kitti import kitti
from ninet.data.pseudo_normals import WEIGHT_ERROR, WEIGHT_REST, WEIGHT_SPARSE
from ninet.pseudo_labels import compute_pseudo_normals


def test_cache_is_picked_up_by_the_kitti_dataset(fixtures, tmp_path):
    root = fixtures / "kitti2015"
    data = kitti(root, "kitti2015", "training")
    written = compute_pseudo_normals(kitti(root, "kitti2015", "training"), tmp_path, "sgbm")
    assert len(written) == 3 and all(p.parent == tmp_path / "kitti2015" for p in written)
    cached = kitti(root, "kitti2015", "training", normals_dir=tmp_path)[0]
    plain = data[0]
    assert cached.normal_valid.float().mean() > 0.9 > plain.normal_valid.float().mean()  # dense vs sparse-only
    assert set(np.unique(cached.normal_weight.numpy())) <= {0.0, WEIGHT_REST, WEIGHT_ERROR, WEIGHT_SPARSE}
    assert (cached.normal_weight == WEIGHT_SPARSE).any()
    norms = cached.normals.norm(dim=0)[cached.normal_valid[0]]
    assert float((norms - 1).abs().max()) < 2e-3  # float16 cache
