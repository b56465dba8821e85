import dataclasses

import cv2
import numpy as np
import pytest

from ninet.data.normals import normals_from_disparity_np
from ninet.data.synth.scene import (
    Ellipse,
    Plane,
    Polygon,
    Strip,
    SynthConfig,
    Texture,
    load_photos,
    render_planes,
    render_scene,
    sample_planes,
)
from ninet.errors import ConfigError, DataError

H, W = 320, 640
#: camera effects off: the views differ only by geometry and the sampling of the right image
CLEAN = SynthConfig(gain_jitter=0.0, bias_jitter=0.0, gamma_jitter=0.0, noise_std=(0.0, 0.0), blur_prob=0.0)
KEYS = {"left", "right", "disparity", "disparity_right", "normals"}
KEYS |= {"occlusion", "occlusion_right", "plane_id", "plane_id_right"}


@pytest.fixture(scope="module")
def clean_scenes():
    return [render_scene(seed, CLEAN) for seed in range(4)]


def one_plane_interior(ids: np.ndarray, k: int = 5) -> np.ndarray:
    """Pixels whose k×k neighbourhood (inside the image) lies on one plane."""
    f = ids.astype(np.float32)
    kernel = np.ones((k, k), np.uint8)
    same = cv2.dilate(f, kernel) == cv2.erode(f, kernel)
    r = k // 2
    same[:r], same[-r:], same[:, :r], same[:, -r:] = False, False, False, False
    return same


def sample_at(image: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """Bilinear reference: image sampled at (xq, y), rows unchanged."""
    ys = np.repeat(np.arange(image.shape[0], dtype=np.float32)[:, None], image.shape[1], axis=1)
    return cv2.remap(image, xq.astype(np.float32), ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def same_plane_in_right(scene, xq):
    """The two right pixels around (xq, y) show the left pixel's plane."""
    rows = np.arange(H)[:, None]
    x0 = np.clip(np.floor(xq).astype(int), 0, W - 1)
    x1 = np.clip(x0 + 1, 0, W - 1)
    ids_r = scene["plane_id_right"]
    return (ids_r[rows, x0] == scene["plane_id"]) & (ids_r[rows, x1] == scene["plane_id"])


def test_outputs_shapes_and_dtypes(clean_scenes):
    s = clean_scenes[0]
    assert set(s) == KEYS
    for key in ("left", "right"):
        assert s[key].shape == (H, W, 3) and s[key].dtype == np.uint8
    for key in ("disparity", "disparity_right"):
        assert s[key].shape == (H, W) and s[key].dtype == np.float32 and np.isfinite(s[key]).all()
    assert s["normals"].shape == (H, W, 3) and s["normals"].dtype == np.float32
    for key in ("occlusion", "occlusion_right"):
        assert s[key].shape == (H, W) and s[key].dtype == bool
    for key in ("plane_id", "plane_id_right"):
        assert s[key].shape == (H, W) and s[key].dtype == np.int32 and s[key].min() >= 0


def test_a_photometric_exactness(clean_scenes):
    xs = np.arange(W, dtype=np.float32)[None, :]
    for s in clean_scenes:
        xq = xs - s["disparity"]
        warped = sample_at(s["right"], xq).astype(np.float32)
        mask = ~s["occlusion"] & one_plane_interior(s["plane_id"]) & same_plane_in_right(s, xq)
        assert mask.mean() > 0.4
        err = np.abs(warped - s["left"].astype(np.float32)).mean(axis=-1)
        assert err[mask].mean() < 2.0
        # and the occluded pixels are genuinely not explained by the right view on the whole
        assert err[mask].mean() < err[s["occlusion"]].mean()


def test_a_camera_effects_are_bounded_differences():
    s = render_scene(0)
    clean = render_scene(0, CLEAN)
    assert np.array_equal(s["disparity"], clean["disparity"])
    assert not np.array_equal(s["left"], clean["left"])
    xq = np.arange(W, dtype=np.float32)[None, :] - s["disparity"]
    mask = ~s["occlusion"] & one_plane_interior(s["plane_id"]) & same_plane_in_right(s, xq)
    err = np.abs(sample_at(s["right"], xq).astype(np.float32) - s["left"].astype(np.float32)).mean(axis=-1)
    assert 0.5 < err[mask].mean() < 15.0


def test_b_left_and_right_disparities_agree(clean_scenes):
    xs = np.arange(W, dtype=np.float32)[None, :]
    for s in clean_scenes:
        xq = xs - s["disparity"]
        mask = ~s["occlusion"] & same_plane_in_right(s, xq)
        assert mask.sum() > 0.97 * (~s["occlusion"]).sum()  # all but sub-pixel slivers at edges
        d_r = sample_at(s["disparity_right"], xq)
        assert np.abs(d_r - s["disparity"])[mask].max() < 0.05
        # occluded pixels inside the right view land on a closer surface there (bar sub-pixel slivers)
        rows = np.arange(H)[:, None]
        x0 = np.clip(np.floor(xq).astype(int), 0, W - 1)
        one_surface = s["plane_id_right"][rows, x0] == s["plane_id_right"][rows, np.clip(x0 + 1, 0, W - 1)]
        hidden = s["occlusion"] & (xq >= 0) & one_surface
        assert hidden.any() and (d_r[hidden] > s["disparity"][hidden] + 1e-3).mean() > 0.999
        assert (xq[~s["occlusion"]] >= 0).all()
        # the other way round: d_R(x, y) == d_L(x + d_R, y) on right pixels visible in the left view
        xq_r = xs + s["disparity_right"]
        d_l = sample_at(s["disparity"], xq_r)
        x0 = np.clip(np.floor(xq_r).astype(int), 0, W - 1)
        ok = ~s["occlusion_right"] & (s["plane_id"][rows, x0] == s["plane_id_right"])
        ok &= s["plane_id"][rows, np.clip(x0 + 1, 0, W - 1)] == s["plane_id_right"]
        assert np.abs(d_l - s["disparity_right"])[ok].max() < 0.05


def test_c_normals_match_the_disparity_gradients(clean_scenes):
    for s in clean_scenes:
        n = s["normals"]
        np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
        assert (n[..., 2] > 0).all()
        interior = one_plane_interior(s["plane_id"])
        assert interior.mean() > 0.5
        for kernel in ("scharr", "sobel"):
            ref, ok = normals_from_disparity_np(s["disparity"], kernel=kernel)
            angle = np.degrees(np.arccos(np.clip((ref * n).sum(-1), -1.0, 1.0)))
            assert angle[interior & ok].max() < 1.0


def test_c_normals_are_the_sampled_planes():
    rng = np.random.default_rng(7)
    planes = sample_planes(rng, CLEAN)
    s = render_planes(planes, CLEAN, rng)
    for i, p in enumerate(planes):
        mine = s["plane_id"] == i
        if mine.any():
            expected = np.array([-p.a, -p.b, 1.0]) / np.sqrt(p.a**2 + p.b**2 + 1)
            np.testing.assert_allclose(s["normals"][mine], np.broadcast_to(expected, (mine.sum(), 3)), atol=1e-6)
            ys, xs = np.nonzero(mine)
            np.testing.assert_allclose(s["disparity"][mine], p.a * xs + p.b * ys + p.c, atol=1e-3)


def gradient_texture(value_x: float, h: int = H + 8, w: int = W + 240) -> np.ndarray:
    """A texture whose colour encodes its pixel column (R), row (G) and a checker (B)."""
    u = np.arange(w)[None, :]
    v = np.arange(h)[:, None]
    rgb = np.stack(np.broadcast_arrays((u * value_x) % 256, (v * 3) % 256, ((u // 4 + v // 4) % 2) * 200), axis=-1)
    return rgb.astype(np.uint8)


def test_d_occlusion_of_a_square_over_a_background():
    d0, d1 = 10.0, 40.0
    # covers the pixels (x, y) ∈ [200, 300] × [100, 200]; edges between pixel centres
    square = Polygon(((199.5, 99.5), (300.5, 99.5), (300.5, 200.5), (199.5, 200.5)))
    planes = [
        Plane(0.0, 0.0, d0, None, Texture.at(gradient_texture(1.0), -4, -4)),
        Plane(0.0, 0.0, d1, square, Texture.at(gradient_texture(2.0, 110, 110), 195, 95)),
    ]
    s = render_planes(planes, CLEAN, np.random.default_rng(0))
    in_square = np.zeros((H, W), bool)
    in_square[100:201, 200:301] = True
    assert np.array_equal(s["plane_id"] == 1, in_square)
    assert np.array_equal(s["disparity"], np.where(in_square, d1, d0).astype(np.float32))
    # left view: the band of d1 − d0 = 30 px left of the square, x ∈ [170, 199], is hidden by the
    # square in the right view; x − d0 < 0 for the first 10 columns
    expected = np.zeros((H, W), bool)
    expected[100:201, 170:200] = True
    expected[:, :10] = True
    assert np.array_equal(s["occlusion"], expected)
    assert s["occlusion"][150].sum() == 30 + 10
    # right view: the square moved to x_r ∈ [160, 260]; the background band it uncovers is x_r ∈ [261, 290],
    # and x_r + d0 > W − 1 for the last 10 columns
    in_square_r = np.zeros((H, W), bool)
    in_square_r[100:201, 160:261] = True
    assert np.array_equal(s["plane_id_right"] == 1, in_square_r)
    expected_r = np.zeros((H, W), bool)
    expected_r[100:201, 261:291] = True
    expected_r[:, W - 10 :] = True
    assert np.array_equal(s["occlusion_right"], expected_r)
    # fronto-parallel planes at whole-pixel disparities: the right view is the left one shifted, exactly
    ys, xs = np.nonzero(~s["occlusion"])
    shift = s["disparity"][ys, xs].astype(int)
    assert np.array_equal(s["right"][ys, xs - shift], s["left"][ys, xs])


def test_d_slanted_plane_right_view_formula():
    a, b, c = 0.3, 0.1, 5.25  # x − d = 0.7·x − 0.1·y − 5.25 is never 0 on the pixel grid
    tex = Texture.at(gradient_texture(1.0, H + 8, 2 * W), -4, -4)
    s = render_planes([Plane(a, b, c, None, tex)], CLEAN)
    ys, xs = np.mgrid[0:H, 0:W]
    np.testing.assert_allclose(s["disparity"], a * xs + b * ys + c, atol=1e-3)
    np.testing.assert_allclose(s["disparity_right"], (a * xs + b * ys + c) / (1 - a), atol=1e-3)
    # the right view samples the texture at x_l = (x_r + b·y + c) / (1 − a); red = texture column = x_l + 4
    x_l = (xs + b * ys + c) / (1 - a)
    inner = x_l < 250  # away from the wrap of (u mod 256)
    assert np.abs(s["right"][..., 0].astype(float) - np.floor(x_l + 4))[inner].max() <= 1.0
    assert np.array_equal(s["occlusion"], a * xs + b * ys + c > xs)


def test_e_determinism():
    s1, s2, s3 = render_scene(11), render_scene(11), render_scene(12)
    for key in KEYS:
        assert np.array_equal(s1[key], s2[key]), key
    assert not np.array_equal(s1["left"], s3["left"])
    assert not np.array_equal(s1["disparity"], s3["disparity"])


def test_f_disparity_range_over_scenes():
    lo, hi = np.inf, -np.inf
    for seed in range(20):
        s = render_scene(seed, CLEAN)
        for key in ("disparity", "disparity_right"):
            assert s[key].min() >= 0.0 and s[key].max() <= 192.0
        lo, hi = min(lo, float(s["disparity"].min())), max(hi, float(s["disparity"].max()))
    assert lo <= 2.0 and hi >= 150.0


def test_f_scene_depth_range_is_log_uniform():
    # a scene's largest disparity is capped at s·max_disp, s log-uniform in scene_disp: the median scene is
    # shallow (the cap's median is max_disp·√(1/8) ≈ 0.35·max_disp), and some scenes still span the range
    config = dataclasses.replace(CLEAN, scene_disp=(0.125, 1.0))
    small = SynthConfig.for_size(64, 128, 64, scene_disp=(0.125, 1.0))
    assert all(render_scene(seed, small)["disparity"].max() <= 64.0 for seed in range(10))
    fixed = [float(render_scene(seed, dataclasses.replace(config, scene_disp=(1.0, 1.0)))["disparity"].max()) for seed in range(12)]
    drawn = [float(render_scene(seed, config)["disparity"].max()) for seed in range(12)]
    assert np.median(drawn) < 0.75 * np.median(fixed)
    assert max(drawn) > 0.6 * config.max_disp
    with pytest.raises(ConfigError, match="scene_disp"):
        SynthConfig(scene_disp=(0.0, 1.0))


@pytest.fixture
def photo_folder(tmp_path):
    rng = np.random.default_rng(0)
    for i in range(3):
        img = cv2.GaussianBlur(rng.integers(0, 256, (96, 128, 3), dtype=np.uint8), (0, 0), 1.0)
        cv2.imwrite(str(tmp_path / f"photo{i}.png"), img)
    red = np.zeros((40, 60, 3), np.uint8)
    red[..., 2] = 255  # BGR on disk
    cv2.imwrite(str(tmp_path / "red.jpg"), red)
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / "broken.png").write_bytes(b"not a png either")
    return tmp_path


def test_g_load_photos(photo_folder):
    photos = load_photos(photo_folder)
    assert len(photos) == 4  # the text file and the undecodable PNG are skipped
    assert all(p.dtype == np.uint8 and p.ndim == 3 and p.shape[2] == 3 for p in photos)
    red = photos[-1]  # sorted by name: photo0..2, red
    assert red.shape == (40, 60, 3) and red[..., 0].mean() > 240 and red[..., 2].mean() < 15  # RGB
    assert max(load_photos(photo_folder, max_side=64)[0].shape[:2]) == 64


def test_g_photo_textured_scenes_differ(photo_folder):
    photos = load_photos(photo_folder)
    cfg = dataclasses.replace(CLEAN, photo_fraction=1.0)
    with_photos = render_scene(5, cfg, photos)
    procedural = render_scene(5, cfg)
    assert not np.array_equal(with_photos["left"], procedural["left"])
    via_config = render_scene(5, dataclasses.replace(cfg, textures=str(photo_folder)))
    assert np.array_equal(via_config["left"], with_photos["left"])
    # photo textures are attached to the surfaces too
    xq = np.arange(W, dtype=np.float32)[None, :] - with_photos["disparity"]
    mask = ~with_photos["occlusion"] & one_plane_interior(with_photos["plane_id"])
    mask &= same_plane_in_right(with_photos, xq)
    err = np.abs(sample_at(with_photos["right"], xq).astype(np.float32) - with_photos["left"]).mean(-1)
    assert err[mask].mean() < 2.0


def test_g_load_photos_errors(tmp_path):
    with pytest.raises(DataError, match=str(tmp_path)):
        load_photos(tmp_path)
    (tmp_path / "readme.md").write_text("no images here")
    with pytest.raises(DataError, match=str(tmp_path)):
        load_photos(tmp_path)
    with pytest.raises(DataError, match="missing"):
        load_photos(tmp_path / "missing")


def test_shapes_against_references():
    rng = np.random.default_rng(3)
    ys = np.arange(0, 60, dtype=np.float32)[:, None] + 0.25
    xs = np.arange(0, 80, dtype=np.float32)[None, :] + 0.5
    pts = [(float(x), float(y)) for y in ys[::3, 0] for x in xs[0, ::3]]
    for _ in range(3):
        theta = np.sort(rng.uniform(0, 2 * np.pi, 7))
        r = rng.uniform(8, 28, 7)
        poly = Polygon(tuple((40 + ri * np.cos(t), 30 + ri * np.sin(t)) for ri, t in zip(r, theta)))
        inside = poly.contains(xs, ys)[::3, ::3].ravel()
        contour = np.asarray(poly.vertices, np.float32).reshape(-1, 1, 2)
        ref = np.array([cv2.pointPolygonTest(contour, p, False) > 0 for p in pts])
        assert (inside == ref).mean() > 0.995  # points on an edge may go either way
    e = Ellipse(40, 30, 20, 10, angle=0.0, inner=0.5)
    u, v = (xs - 40) / 20, (ys - 30) / 10
    assert np.array_equal(e.contains(xs, ys), (u**2 + v**2 <= 1) & (u**2 + v**2 >= 0.25))
    strip = Strip(40, 30, 40, 2, angle=np.pi / 2)  # vertical: x ∈ [39, 41], y ∈ [10, 50]
    assert np.array_equal(strip.contains(xs, ys), (np.abs(xs - 40) <= 1) & (np.abs(ys - 30) <= 20))
    x0, y0, x1, y1 = e.bounds()
    assert (x0, y0, x1, y1) == pytest.approx((20, 20, 60, 40))


def test_thin_objects_are_1_to_4_px_wide_and_visible_in_both_views():
    cfg = dataclasses.replace(CLEAN, thin_fraction=1.0, foreground_prob=0.0, objects=(6, 6))
    rng = np.random.default_rng(1)
    planes = sample_planes(rng, cfg)
    assert len(planes) > 3
    for p in planes[1:]:
        if isinstance(p.shape, Strip):
            width = p.shape.width
        else:  # a ring: the hole is the ellipse scaled by `inner`
            assert isinstance(p.shape, Ellipse) and p.shape.inner > 0
            width = p.shape.ry * (1 - p.shape.inner)
        assert 1.0 <= width <= 4.0 + 1e-9
    s = render_planes(planes, cfg, rng)
    for view in ("plane_id", "plane_id_right"):
        assert len(np.unique(s[view])) > 3


def test_bad_config_and_planes():
    with pytest.raises(ConfigError, match="max_slope"):
        SynthConfig(max_slope=0.9)
    with pytest.raises(ConfigError, match="objects"):
        SynthConfig(objects=(5, 2))
    with pytest.raises(ConfigError, match="background"):
        render_planes([Plane(0, 0, 5, Ellipse(10, 10, 5, 5))])
    with pytest.raises(ConfigError, match="a = 1.2"):
        render_planes([Plane(0, 0, 5), Plane(1.2, 0, 5, Ellipse(10, 10, 5, 5))])
