import json

import pytest

from ninet import get_config
from ninet_cli.main import main
from tests.conftest import VARIANTS


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_lists_every_variant_with_its_flags(capsys):
    code, out, _ = run(capsys, "variants", "--json")
    assert code == 0
    rows = json.loads(out)
    assert [r["name"] for r in rows] == VARIANTS
    for row in rows:
        config = get_config(row["name"])
        assert row["normal_branch"] is config.normal_branch
        assert row["attention"] is config.attention
        assert row["dynamic_filtering"] is config.dynamic_filtering
        assert row["propagation"] in ("none", "local", "nonlocal") and row["propagation"] == config.propagation
        assert isinstance(row["params"], int) and row["params"] > 0
    by_name = {r["name"]: r for r in rows}
    assert by_name["arl-ndp"]["propagation"] == "nonlocal" and by_name["arl-ldp"]["propagation"] == "local"


def test_full_width_json(capsys):
    code, out, _ = run(capsys, "variants", "--width", "full", "--json")
    assert code == 0
    params = {r["name"]: r["params"] for r in json.loads(out)}
    assert 140e6 < params["arl-ndp"] < 152e6


def test_table_names_every_variant(capsys):
    code, out, _ = run(capsys, "variants")
    assert code == 0
    for name in VARIANTS:
        assert name in out
    assert "GFLOPs" in out


def test_one_variant_config(capsys):
    code, out, _ = run(capsys, "variants", "ndp", "--json")
    assert code == 0
    assert json.loads(out) == get_config("ndp").to_dict()


@pytest.mark.parametrize("args", [("variants", "nope"), ("variants", "--width", "huge")])
def test_bad_input_is_one_line_exit_2(capsys, args):
    code, out, err = run(capsys, *args)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    if args[1] == "nope":
        assert all(name in err for name in VARIANTS)
