import tomllib

import pytest

import ninet
from ninet.config import NINetConfig
from ninet.errors import ConfigError, UnknownVariantError
from ninet.registry import parse_variant, read_variant
from tests.conftest import ROOT, VARIANTS


def test_every_variant_file_is_registered_once_by_name():
    files = sorted(p.stem for p in (ROOT / "variants").glob("*.toml"))
    assert sorted(VARIANTS) == files


def test_default_model_is_lite_arl_ndp():
    model = ninet.create_model()
    assert model.config.name == "arl-ndp" and model.config.width == "lite"


def test_unknown_variant_lists_known_names():
    with pytest.raises(UnknownVariantError) as info:
        ninet.create_model("nope")
    for name in VARIANTS:
        assert name in str(info.value)


def test_unknown_override_lists_valid_options():
    with pytest.raises(ConfigError, match="unknown option.*propagation_iterations"):
        ninet.create_model("arl-ndp", propagation_iteratons=2)


@pytest.mark.parametrize(
    "override",
    [{"propagation": "global"}, {"max_disp": 100}, {"width": "huge"}, {"width": -1.0}, {"attention": "yes"}, {"dynamic_kernel": 4}],
)
def test_bad_override_values(override):
    with pytest.raises(ConfigError):
        ninet.get_config("arl-ndp", **override)


def test_overrides_resolve_and_widths_are_named():
    config = ninet.get_config("ndp", width="full", propagation_iterations=3)
    assert config.width_multiplier == 1.0 and config.propagation_iterations == 3
    assert ninet.get_config("ndp").width_multiplier == 0.25
    assert ninet.get_config("ndp", width=0.5).width_multiplier == 0.5


def test_config_dict_round_trip():
    config = ninet.get_config("arl-ldp", width="full", squeezed_volume=True)
    assert NINetConfig.from_dict(config.to_dict()) == config


@pytest.mark.parametrize(
    "text, problem",
    [
        ("max_disp = 192\n", "missing \\[modules\\]"),
        ("max_disp = 192\n[modules]\nnormal_branch = true\n", "missing attention"),
        ("[modules]\nnormal_branch=true\nattention=true\ndynamic_filtering=true\npropagation='none'\n", "max_disp"),
        ("max_disp = = 192", "not valid TOML"),
        ("max_disp=192\nfoo=1\n[modules]\nnormal_branch=true\nattention=true\ndynamic_filtering=true\npropagation='none'\n", "unknown option"),
        ("name='x'\nmax_disp=192\n[modules]\nnormal_branch=true\nattention=true\ndynamic_filtering=true\npropagation='none'\n", "named by its file name \\('x'\\)"),
        ("table1_row=0\nmax_disp=192\n[modules]\nnormal_branch=true\nattention=true\ndynamic_filtering=true\npropagation='none'\n", "table1_row"),
    ],
)
def test_bad_variant_files_name_the_file(text, problem):
    with pytest.raises(ConfigError, match=problem) as info:
        parse_variant(text, "variants/x.toml")
    assert str(info.value).startswith("variants/x.toml")


def test_a_variant_is_named_by_its_file_name(tmp_path):
    path = tmp_path / "my-variant.toml"
    path.write_text("max_disp = 96\n[modules]\nnormal_branch = false\nattention = false\ndynamic_filtering = false\n"
                    "propagation = 'none'\n")  # fmt: skip
    config = read_variant(path)
    assert config.name == "my-variant" and config.max_disp == 96 and not config.normal_branch
    for name in VARIANTS:  # the bundled records: no name field, the file name is the name
        text = (ROOT / "variants" / f"{name}.toml").read_text()
        assert "name" not in tomllib.loads(text) and ninet.get_config(name).name == name


def test_the_listing_follows_table1_rows():
    rows = [tomllib.loads((ROOT / "variants" / f"{name}.toml").read_text())["table1_row"] for name in VARIANTS]
    assert rows == list(range(1, len(VARIANTS) + 1))
