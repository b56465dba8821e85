"""torchrun restarts (issue 8 part 5): ``ninet train`` under ``torchrun --nproc-per-node 2 --max-restarts 3``
(gloo on CPU). Killing one rank mid-run makes torchrun restart both; the restarted command resumes its
named run from the newest checkpoint and ends with the weights of an uninterrupted 2-rank run. A peer
that hangs (SIGSTOP) ends the job after the process-group timeout instead of stalling it.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from ninet.checkpoint import read_metadata, read_tensors
from ninet.train.manifest import MANIFEST
from ninet.train.run_dir import LAST
from tests.train.test_distributed import _free_port

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
STEPS = 6
TRAIN = ["train", "--variant", "arl-ndp", "--width", "0.125", "--data", "synth:32@64x128", "--crop", "64x128",
         "--batch-size", "1", "--precision", "fp32", "--device", "cpu", "--freeze-bn", "--steps", str(STEPS),
         "--checkpoint-every", "1", "--log-every", "1", "--name", "run"]  # fmt: skip


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT", "NINET_DEBUG")}  # fmt: skip
    env.update(OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])]), **extra)
    return env


def torchrun(out: Path, restarts: int, **env: str) -> subprocess.Popen:
    out.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc-per-node", "2",
               "--max-restarts", str(restarts), "--master-addr", "127.0.0.1", "--master-port", str(_free_port()),
               "-m", "ninet_cli.main", *TRAIN, "--out", str(out)]  # fmt: skip
    log = open(out / "torchrun.log", "w")
    return subprocess.Popen(command, cwd=out, env=_env(**env), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def finish(proc: subprocess.Popen, out: Path, timeout: float = 400) -> int:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise AssertionError(f"torchrun did not end in {timeout} s:\n{(out / 'torchrun.log').read_text()[-4000:]}") from None


def rank_pid(agent: int, rank: int) -> int | None:
    """The pid of the worker with RANK=rank among the children of the torchrun agent ``agent``."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            env = Path(f"/proc/{entry}/environ").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        if ppid == agent and f"RANK={rank}".encode() in env:
            return int(entry)
    return None


def newest_step(run: Path) -> int:
    try:
        return json.loads((run / MANIFEST).read_text())["checkpoints"][0]["step"]
    except (OSError, ValueError, KeyError, IndexError):
        return 0


def losses(run: Path) -> dict[int, list[float]]:
    rows: dict[int, list[float]] = {}
    for line in (run / "metrics.jsonl").read_text().splitlines():
        row = json.loads(line)
        if "loss" in row:
            rows.setdefault(row["step"], []).append(row["loss"])
    return rows


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("straight")
    assert finish(torchrun(out, restarts=0), out) == 0, (out / "torchrun.log").read_text()[-4000:]
    return out / "run"


def test_a_killed_rank_is_restarted_and_the_run_resumes_to_the_same_weights(tmp_path, uninterrupted):
    proc = torchrun(tmp_path, restarts=3)
    run = tmp_path / "run"
    deadline = time.monotonic() + 300
    while newest_step(run) < 3:
        assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "torchrun.log").read_text()[-4000:]
        time.sleep(0.05)
    killed_after = newest_step(run)
    victim = rank_pid(proc.pid, 1)
    assert victim is not None, "no rank-1 worker found under the torchrun agent"
    os.kill(victim, signal.SIGKILL)
    assert finish(proc, tmp_path) == 0, (tmp_path / "torchrun.log").read_text()[-4000:]
    log = (tmp_path / "torchrun.log").read_text()
    starts = [int(line.split(" steps from ")[1].split()[0]) for line in log.splitlines() if " steps from " in line]
    assert starts[0] == 0 and len(starts) == 2 and starts[1] >= killed_after, log[-4000:]  # rank 0 prints once per attempt
    assert read_metadata(run / LAST)["step"] == STEPS
    a, b = read_tensors(uninterrupted / LAST), read_tensors(run / LAST)
    assert all(torch.equal(a[k], b[k]) for k in a), "restarted run differs from the uninterrupted one"
    rows = losses(run)
    assert sorted(rows) == list(range(1, STEPS + 1)) and all(len(v) == 1 for v in rows.values())  # no step logged twice
    assert {s: v[0] for s, v in rows.items()} == {s: v[0] for s, v in losses(uninterrupted).items()}
    assert not (tmp_path / "run-1").exists()  # the restart continued the named run, it did not start a new one


def test_the_manifest_names_exactly_the_kept_checkpoint_files(uninterrupted):
    manifest = json.loads((uninterrupted / MANIFEST).read_text())
    assert [e["step"] for e in manifest["checkpoints"]] == [STEPS, STEPS - 1]
    names = sorted(p.name for p in (uninterrupted / "checkpoints").iterdir())
    assert names == sorted(Path(f["file"]).name for e in manifest["checkpoints"] for f in e["files"].values())


def test_a_first_attempt_refuses_a_name_that_holds_another_run(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text("{}")
    proc = torchrun(tmp_path, restarts=0)
    assert finish(proc, tmp_path, timeout=200) != 0
    errors = [line for line in (tmp_path / "torchrun.log").read_text().splitlines() if line.startswith("error:")]
    assert errors and all("already holds a run" in line for line in errors), errors


def test_a_hung_peer_ends_the_job_after_the_process_group_timeout(tmp_path):
    proc = torchrun(tmp_path, restarts=0, NINET_DIST_TIMEOUT="10")
    run = tmp_path / "run"
    deadline = time.monotonic() + 300
    while newest_step(run) < 2:
        assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "torchrun.log").read_text()[-4000:]
        time.sleep(0.05)
    victim = rank_pid(proc.pid, 1)
    assert victim is not None
    os.kill(victim, signal.SIGSTOP)  # alive but silent: a hung peer
    stopped = time.monotonic()
    try:
        code = finish(proc, tmp_path, timeout=200)
    finally:
        try:
            os.kill(victim, signal.SIGKILL)
        except ProcessLookupError:
            pass
    waited = time.monotonic() - stopped
    log = (tmp_path / "torchrun.log").read_text()
    assert code != 0 and re.search(r"exitcode\s*:\s*1\b", log), log[-4000:]  # the worker's own exit code: 1
    assert waited < 150, f"the job took {waited:.0f} s to notice a hung peer"
    errors = [line for line in log.splitlines() if line.startswith("error:")]
    assert any("lost a peer" in line for line in errors), log[-4000:]
