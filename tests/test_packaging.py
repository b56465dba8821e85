"""A non-editable install of the built wheel, in a fresh venv, still finds the variant files."""

import json
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from tests.conftest import ROOT, VARIANTS


@pytest.mark.slow
def test_wheel_in_fresh_venv_finds_variants(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(ROOT)],
        check=True, timeout=300,
    )  # fmt: skip
    (wheel,) = dist.glob("ninet-*.whl")
    import zipfile

    names = zipfile.ZipFile(wheel).namelist()
    assert {f"ninet/variants/{v}.toml" for v in VARIANTS} <= set(names)
    bundled = {f"ninet/weights/{p.name}" for p in (ROOT / "ninet" / "weights").iterdir() if p.suffix in (".safetensors", ".md")}
    assert bundled <= set(names), f"bundled files missing from the wheel: {sorted(bundled - set(names))}"
    sources = {str(p.relative_to(ROOT)) for package in ("ninet", "ninet_cli") for p in (ROOT / package).rglob("*.py")}
    assert sources <= set(names), f"modules missing from the wheel: {sorted(sources - set(names))}"

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)  # this environment's pip installs into it (--python): no ensurepip
    python = env_dir / "bin" / "python"
    site = Path(subprocess.check_output([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True).strip())
    # the heavy dependencies come from this environment's site-packages (no network); ninet itself only from the wheel
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True, timeout=300)  # fmt: skip

    where = subprocess.check_output([str(python), "-c", "import ninet; print(ninet.__file__)"], text=True, cwd=tmp_path)
    assert where.strip().startswith(str(site))
    out = subprocess.check_output([str(env_dir / "bin" / "ninet"), "variants", "--json"], text=True, cwd=tmp_path, timeout=300)
    assert [row["name"] for row in json.loads(out)] == VARIANTS
