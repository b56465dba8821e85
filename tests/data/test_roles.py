"""The role table against the fixtures' README (the independent statement of each folder's role)."""

import re

import pytest

from ninet.data import roles
from ninet.data.spec import open_dataset
from ninet.errors import DataError


def readme_roles(fixtures) -> dict[str, str]:
    """folder → role as the README states it: the role table's rows and the sentence on the older folders."""
    text = (fixtures / "README.md").read_text()
    found = {}
    for line in text.splitlines():
        row = re.match(r"\| `([^`]+)` \|[^|]*\| \*\*(validation|test|unlabelled)\*\* \|", line)
        if row:
            found[row.group(1).split("<")[0].rstrip("/")] = row.group(2)
        elif line.startswith("Roles of the folders above this section:"):
            role = re.search(r"\*\*(\w+)\*\* for", line).group(1)
            found.update({name.rstrip("/"): role for name in re.findall(r"`([^`]+)`", line)})
    return found


def test_every_folder_has_the_readme_role(fixtures):
    stated = readme_roles(fixtures)
    assert len(stated) == 12 and set(stated.values()) == {"validation", "test", "unlabelled"}
    for folder, role in stated.items():
        assert roles.role_of(fixtures / folder, fixtures) == role, folder
    for folder, role in roles.ROLES.items():
        assert any(folder == f or f.startswith(folder + "/") for f in stated if stated[f] == role), folder
    assert roles.role_of(fixtures / "textures", fixtures) is None


def test_specs_per_role_open_with_their_pair_counts(fixtures):
    counts = {
        "validation": [26, 10],
        "test": [7, 3, 2, 2, 1, 12],
        "unlabelled": [15, 19, 56, 10],
    }
    for role, expected in counts.items():
        specs = roles.specs(fixtures, role)
        assert [len(open_dataset(spec, split="val")) for spec in specs] == expected, role
    assert roles.validation_specs(fixtures) == [
        f"middlebury:{fixtures / 'middlebury2005_2006'}",
        f"drivingstereo:{fixtures / 'drivingstereo'}",
    ]
    assert roles.test_specs(fixtures) == roles.specs(fixtures, "test")
    assert roles.unlabelled_specs(fixtures) == roles.specs(fixtures, "unlabelled")


def test_unlabelled_specs_have_no_ground_truth_and_labelled_ones_do(fixtures):
    for spec in roles.unlabelled_specs(fixtures):
        data = open_dataset(spec)
        assert all(r.disparity is None for r in data.records) and not data[0].has_disparity, spec
    for spec in roles.validation_specs(fixtures):
        assert open_dataset(spec)[0].has_disparity, spec


def test_absent_folders_are_left_out_and_bad_input_raises(tmp_path):
    (tmp_path / "karlsruhe").mkdir()
    assert roles.unlabelled_specs(tmp_path) == [f"karlsruhe:{tmp_path / 'karlsruhe'}"]
    assert roles.validation_specs(tmp_path) == []
    with pytest.raises(DataError, match="unknown data role"):
        roles.specs(tmp_path, "training")
    with pytest.raises(DataError, match="not a folder"):
        roles.specs(tmp_path / "nowhere", "test")


def test_spec_roles_name_the_listed_folders_a_spec_reads(tmp_path):
    from ninet.data.roles import spec_roles

    root = tmp_path / "data"
    assert spec_roles(f"kitti2015:{root}/kitti2015@training") == {"kitti2015": "test"}
    assert spec_roles(f"middlebury:{root}/middlebury2014/MiddEval3/testQ") == {"middlebury2014/MiddEval3/testQ": "unlabelled"}
    assert spec_roles(f"karlsruhe:{root}/karlsruhe/2010_03_09_drive_0023,drivingstereo:{root}/drivingstereo") == {
        "karlsruhe": "unlabelled", "drivingstereo": "validation",
    }  # fmt: skip
    assert spec_roles(f"folder:{tmp_path}/my_pairs") == {} and spec_roles("synth:8") == {}
    # a proxy folder has the roles of the pairs it was made from
    proxies = tmp_path / "proxies"
    proxies.mkdir()
    (proxies / "proxies.json").write_text(
        '{"format_version": 1, "teacher": {"spec": "kitti2012:%s/kitti2012"}, "pairs": []}' % root
    )
    assert spec_roles(f"proxy:{proxies}") == {"kitti2012": "test"}
