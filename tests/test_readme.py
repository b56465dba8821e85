"""The README's Python example runs as written, and its first code block is the two commands CI runs."""

import os
import re

from tests.conftest import ROOT


def test_python_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    (example,) = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(example, "README.md", "exec"), scope)
    out, model, meta = scope["out"], scope["model"], scope["meta"]
    assert out.disparity.shape == (1, 1, 375, 1242) and out.normals.shape == (1, 3, 375, 1242)
    assert meta["metrics"] == {"epe": 1.2} and model.config.name == "arl-ndp"
    assert os.path.exists("model.safetensors")


def test_first_code_block_is_two_one_line_commands():
    block = re.search(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S).group(1)
    lines = block.strip().splitlines()
    assert len(lines) == 2 and "pytest" in lines[1]
