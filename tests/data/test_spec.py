import pytest

from ninet.data.spec import StereoConcat, open_dataset, parse_spec, parse_specs
from ninet.data.synth.dataset import VALIDATION_SEED_OFFSET, SyntheticDataset
from ninet.errors import DataError


def test_parse_kinds_paths_and_options():
    spec = parse_spec("sceneflow:/data/sf@final@test")
    assert (spec.kind, spec.paths, spec.flags, spec.split) == ("sceneflow", ("/data/sf",), ("final", "test"), "test")
    assert parse_spec("folder:/d@left=*_L.png@right=*_R.png").options == {"left": "*_L.png", "right": "*_R.png"}
    assert parse_spec("synth").kind == "synth" and parse_spec("synth:20").paths == ("20",)


def test_commas_join_paths_and_specs():
    specs = parse_specs("kitti:/a,/b,synth:100,sceneflow:/c")
    assert [(s.kind, s.paths) for s in specs] == [("kitti", ("/a", "/b")), ("synth", ("100",)), ("sceneflow", ("/c",))]


@pytest.mark.parametrize("text, message", [("imagenet:/x", "unknown dataset spec"), ("kitti2015", "needs a path"), ("", "empty")])
def test_bad_specs(text, message):
    with pytest.raises(DataError, match=message):
        parse_specs(text)


def test_open_synth_and_unknown_options():
    data = open_dataset("synth:3@64x96@seed=5")
    assert isinstance(data, SyntheticDataset) and len(data) == 3 and data.config.height == 64 and data.seed == 5
    assert open_dataset("synth:2", split="val").seed == VALIDATION_SEED_OFFSET
    with pytest.raises(DataError, match="unknown option"):
        open_dataset("synth:2@colour=red")
    with pytest.raises(DataError, match="positive scene count"):
        open_dataset("synth:zero")


def test_synth_generator_settings_from_the_spec():
    data = open_dataset("synth:2@64x128@objects=20:30@photo_fraction=0.9@max_slope=0.3")
    c = data.config
    assert (c.objects, c.photo_fraction, c.max_slope, c.height) == ((20, 30), 0.9, 0.3, 64)
    assert c.object_size == open_dataset("synth:2@64x128").config.object_size  # untouched settings keep their size scaling
    scene = data.load_arrays(0)
    assert scene["left"].shape == (64, 128, 3)
    for text, words in (("synth:2@objects=20", "expected min:max"), ("synth:2@objects=a:b", "expected min:max"),
                        ("synth:2@photo_fraction=lots", "expected a number"), ("synth:2@max_slope=0.9", "max_slope")):  # fmt: skip
        with pytest.raises(DataError, match=words):
            open_dataset(text)


def test_combined_datasets(fixtures):
    data = open_dataset(f"kitti2015:{fixtures / 'kitti2015'}@training,synth:4@64x96")
    assert isinstance(data, StereoConcat) and len(data) == 3 + 4
    assert data.splits() == {"kitti2015/training": 3, "synth/train": 4}


def test_kitti_needs_two_paths(fixtures):
    with pytest.raises(DataError, match="two paths"):
        open_dataset(f"kitti:{fixtures / 'kitti2015'}")


def test_every_kind_has_a_natural_split():
    from ninet.data.spec import KINDS, NATURAL_SPLITS

    assert set(NATURAL_SPLITS) == set(KINDS)
    assert {NATURAL_SPLITS[k] for k in ("drivingstereo", "eth3d", "karlsruhe", "kitti_raw", "middlebury")} == {"all"}


def test_whole_folder_kinds_ignore_the_callers_split(fixtures):
    for split in ("train", "val", "test"):
        assert len(open_dataset(f"karlsruhe:{fixtures / 'karlsruhe'}", split=split)) == 56
        assert len(open_dataset(f"drivingstereo:{fixtures / 'drivingstereo'}", split=split)) == 10
    assert len(open_dataset(f"drivingstereo:{fixtures / 'drivingstereo'}@test")) == 0  # the spec's own split
    with pytest.raises(DataError, match="unknown option"):
        open_dataset(f"eth3d:{fixtures / 'eth3d'}@noc")
