"""Process-level faults against ``ninet train``: SIGKILL anywhere, SIGTERM from a scheduler, bad arguments.

Every run here is a real ``ninet`` process (cwd = a temporary folder). A killed run resumed with
``ninet train --resume RUN`` (as often as it takes) must end with exactly the weights and the
per-step training losses of one uninterrupted run.
"""

from __future__ import annotations

import inspect
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import torch

from ninet.checkpoint import read_metadata, read_tensors
from ninet.train.manifest import MANIFEST
from ninet.train.run_dir import LAST, METRICS, STATE
from ninet.train.state import load_training_state
from tests.conftest import SOAK, THREADS

ROOT = Path(__file__).resolve().parents[2]
STEPS = 6  # synth:12 at batch 2: one epoch, a checkpoint after every step, validation at the end
OPTIONS = ["--variant", "arl-ndp", "--width", "0.125", "--data", "synth:12@64x128", "--crop", "64x128", "--batch-size", "2",
           "--precision", "fp32", "--device", "cpu", "--checkpoint-every", "1"]  # fmt: skip
TIMEOUT = 120  # seconds for any one process


def _has_log_every() -> bool:
    from ninet_cli.train import train_command

    return "log_every" in inspect.signature(train_command).parameters


# `ninet train` has no --log-every (the default logs every 10th step): while it lacks one, the
# launcher sets TrainConfig.log_every = 1 in the child before handing argv to the real CLI entry
# point, so that every step's loss reaches metrics.jsonl. Nothing else differs from `ninet ...`.
_SHIM = """\
import sys
from ninet.train.config import TrainConfig
_post_init = TrainConfig.__post_init__
def _log_every_step(self):
    self.log_every = 1
    _post_init(self)
TrainConfig.__post_init__ = _log_every_step
from ninet_cli.main import run
sys.argv[0] = "ninet"
run()
"""


def ninet_command(*args: str) -> list[str]:
    if args[:1] == ("train",) and "--resume" not in args and _has_log_every():
        return [sys.executable, "-m", "ninet_cli.main", *args, "--log-every", "1"]
    if _has_log_every():
        return [sys.executable, "-m", "ninet_cli.main", *args]
    return [sys.executable, "-c", _SHIM, *args]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("NINET_DEBUG", "WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")}  # fmt: skip
    env["OMP_NUM_THREADS"] = str(THREADS)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


class Proc:
    """A ``ninet`` child process with its stdout/stderr in files."""

    count = 0

    def __init__(self, cwd: Path, *args: str):
        Proc.count += 1
        self.logs = cwd / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.out_path, self.err_path = self.logs / f"{Proc.count}.out", self.logs / f"{Proc.count}.err"
        self.started = time.monotonic()
        with open(self.out_path, "w") as out, open(self.err_path, "w") as err:
            self.popen = subprocess.Popen(ninet_command(*args), cwd=cwd, env=_env(), stdout=out, stderr=err)

    def wait(self) -> int:
        try:
            return self.popen.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            raise AssertionError(f"ninet did not finish in {TIMEOUT} s; stderr:\n{self.stderr}") from None

    def running(self) -> bool:
        return self.popen.poll() is None

    @property
    def stdout(self) -> str:
        return self.out_path.read_text()

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()


def run_ninet(cwd: Path, *args: str) -> tuple[int, str, str]:
    proc = Proc(cwd, *args)
    return proc.wait(), proc.stdout, proc.stderr


def fresh_args(out: Path, steps: int = STEPS) -> list[str]:
    return ["train", *OPTIONS, "--out", str(out), "--name", "run", "--steps", str(steps)]


def train_rows(run: Path) -> list[dict]:
    """The training rows of metrics.jsonl (a line still being written is ignored)."""
    rows = []
    if (run / METRICS).exists():
        for line in (run / METRICS).read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "loss" in row:
                rows.append(row)
    return rows


def losses(run: Path) -> list[tuple[int, float]]:
    return [(r["step"], r["loss"]) for r in train_rows(run)]


def assert_same_weights(actual: dict[str, torch.Tensor], expected: dict[str, torch.Tensor]) -> None:
    assert actual.keys() == expected.keys()
    different = [k for k in expected if not torch.equal(actual[k], expected[k])]
    assert not different, (
        f"{len(different)} of {len(expected)} tensors differ from the uninterrupted run, e.g. {different[:3]}"
    )


@dataclass
class Reference:
    weights: dict[str, torch.Tensor]
    losses: list[tuple[int, float]]
    seconds: float


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Reference:
    """One uninterrupted run of STEPS steps."""
    cwd = tmp_path_factory.mktemp("reference")
    start = time.monotonic()
    code, _, err = run_ninet(cwd, *fresh_args(cwd / "runs"))
    assert code == 0, err
    run = cwd / "runs" / "run"
    ref = Reference(read_tensors(run / LAST), losses(run), time.monotonic() - start)
    assert [s for s, _ in ref.losses] == list(range(1, STEPS + 1)), "expected one logged loss per step"
    assert read_metadata(run / LAST)["step"] == STEPS
    return ref


# ------------------------------------------------------------------------------------- killing
def _role(name: str) -> str | None:
    if name.startswith(".step-"):
        return STATE if ".train.safetensors." in name else LAST
    if name.startswith(f".{MANIFEST}."):
        return MANIFEST
    return None


class Watch:
    """Polls a run folder and its checkpoints/ for the temporary files of checkpoint writes, new ones only.

    A checkpoint writes ``checkpoints/.step-N.safetensors.*.tmp`` (the weights, role LAST),
    ``checkpoints/.step-N.train.safetensors.*.tmp`` (the training state, role STATE), then
    ``.manifest.json.*.tmp`` (role MANIFEST); each is renamed into place when complete.
    """

    def __init__(self, run: Path):
        self.run = run
        self.initial: set[str] = set(self._tmps())
        self.seen: set[str] = set(self.initial)

    def _tmps(self) -> list[str]:
        found = []
        for folder in (self.run, self.run / "checkpoints"):
            try:
                names = os.listdir(folder)
            except FileNotFoundError:
                continue
            found += [str((folder / n).relative_to(self.run)) for n in names if n.endswith(".tmp") and _role(n)]
        return found

    def new(self, *roles: str) -> list[str]:
        """New temporary files (paths relative to the run) of any of ``roles`` since the last call."""
        fresh = [n for n in self._tmps() if n not in self.seen]
        self.seen.update(fresh)
        return [n for n in fresh if _role(Path(n).name) in roles]


def _poll(proc: Proc, condition, what: str) -> bool:
    """Wait for ``condition()``; False if the process ended first."""
    deadline = time.monotonic() + TIMEOUT
    while not condition():
        if not proc.running():
            return False
        if time.monotonic() > deadline:
            proc.popen.kill()
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.001)
    return True


@dataclass
class KillReport:
    reached: bool  # False: the process ended before the kill point
    during_write: bool = False  # a checkpoint file was half-written when the process died


def kill_at(proc: Proc, run: Path, plan: tuple) -> KillReport:
    """SIGKILL ``proc`` at ``plan``:

    * ``("delay", s)``: ``s`` seconds after the start (typically before any checkpoint);
    * ``("writing", role, n)``: as soon as the n-th write of ``role`` (LAST, STATE, MANIFEST) by this process begins;
    * ``("after", n, s)``: ``s`` seconds after this process's n-th training-state write completed;
    * ``("unlisted", n)``: as soon as step n's training state is complete while the manifest does not name it yet.
    """
    watch = Watch(run)
    kind = plan[0]
    if kind == "delay":
        reached = _poll(proc, lambda: time.monotonic() - proc.started >= plan[1], "the delay")
    elif kind == "writing":
        _, name, n = plan
        found: list[str] = []
        reached = _poll(proc, lambda: bool(found.extend(watch.new(name)) or len(found) >= n), f"write {n} of {name}")
    elif kind == "after":
        _, n, extra = plan
        found = []
        reached = _poll(proc, lambda: bool(found.extend(watch.new(STATE)) or len(found) >= n), f"state write {n}")
        reached = reached and _poll(proc, lambda: not (run / found[n - 1]).exists(), "the state write to finish")
        if reached and extra:
            time.sleep(extra)
            reached = proc.running()
    elif kind == "unlisted":
        state = run / "checkpoints" / f"step-{plan[1]:08d}.train.safetensors"
        reached = _poll(proc, lambda: state.exists() and _manifest_step(run) < plan[1], f"step {plan[1]} unlisted")
    else:
        raise ValueError(plan)
    if not reached:
        return KillReport(False)
    proc.popen.send_signal(signal.SIGKILL)
    proc.wait()
    if proc.popen.returncode == 0:  # it finished just before the signal
        return KillReport(False)
    assert proc.popen.returncode == -signal.SIGKILL, proc.stderr
    # atomic writes rename their temporary file on success: one left behind was being written; files of a
    # step the manifest does not name were complete but not yet committed
    left = [n for n in watch._tmps() if n not in watch.initial]
    return KillReport(True, bool(left) or kind == "unlisted")


@dataclass
class TrialLog:
    kills: int = 0
    during_write: int = 0
    refused: int = 0  # --resume of a run killed before its first checkpoint
    resumed: int = 0  # resumes that continued from a checkpoint (and ran until done or killed)
    lost: list[int] = field(default_factory=list)  # per kill: steps completed but not in the newest checkpoint
    events: list[str] = field(default_factory=list)


def run_with_kills(cwd: Path, plans: list[tuple]) -> tuple[Path, TrialLog]:
    """Start a run, SIGKILL it at each of ``plans`` in turn, resume until done; the run folder."""
    out, run = cwd / "runs", cwd / "runs" / "run"
    log = TrialLog()
    plans = list(plans)
    resume = False
    while True:
        proc = Proc(cwd, *(["train", "--resume", str(run)] if resume else fresh_args(out)))
        if plans:
            plan = plans.pop(0)
            report = kill_at(proc, run, plan)
            if not report.reached:
                plans.insert(0, plan)  # the process ended first (e.g. a refused --resume): keep it for the next one
            if report.reached:
                log.kills += 1
                log.during_write += report.during_write
                done = max((r["step"] for r in train_rows(run)), default=0)
                log.lost.append(done - _manifest_step(run))
                assert log.lost[-1] <= 1, f"a kill lost {log.lost[-1]} steps; the checkpoint interval is 1"
                log.events.append(
                    f"{'resume' if resume else 'fresh'} killed{' mid-write' if report.during_write else ''}"
                )
                log.resumed += resume
                resume = True
                continue
        code = proc.wait()
        if resume and code == 2:
            # killed before the first checkpoint: not resumable, and it says so in one line
            lines = proc.stderr.strip().splitlines()
            assert len(lines) == 1 and ("not a ninet run" in lines[0] or "nothing to resume" in lines[0]), proc.stderr
            assert "Traceback" not in proc.stderr
            log.refused += 1
            log.events.append("resume refused: " + lines[0])
            shutil.rmtree(run, ignore_errors=True)  # (killed before it even made the folder)
            resume = False
            continue
        assert code == 0, proc.stderr
        log.resumed += resume
        log.events.append(f"{'resume' if resume else 'fresh'} finished")
        return run, log


def _plans(trial: int) -> list[tuple]:
    """The kill points of one trial (seeded: the same points on every run of the suite)."""
    rng = random.Random(20240611 + trial)
    kind = KINDS[trial % len(KINDS)]
    if kind == "state":  # while writing a training state (the 2nd or later: an older checkpoint is complete)
        return [("writing", STATE, rng.randint(2, STEPS - 1))]
    if kind == "last":  # while writing the weights (the previous checkpoint is complete)
        return [("writing", LAST, rng.randint(1, STEPS - 1))]
    if kind == "manifest":  # both files of a step complete, its manifest not yet written (hashing, linking)
        return [("unlisted", rng.randint(2, STEPS - 1))]
    if kind == "after":  # at a random moment after a checkpoint: in a step, the weights write, validation
        return [("after", rng.randint(1, STEPS - 2), rng.uniform(0.0, 0.3))]
    if kind == "twice":  # kill the resumed run too
        return [("writing", STATE, rng.randint(2, 4)), ("after", 1, rng.uniform(0.0, 0.2))]
    # before the first checkpoint (the --resume is refused, the run restarts), then once more
    return [("delay", rng.uniform(0.1, 0.6)), ("writing", STATE, rng.randint(2, STEPS - 1))]


KINDS = ("state", "last", "manifest", "after", "twice", "early", "after")
#: one kill during a state write, one between checkpoints (a kill with a step's files complete and its
#: manifest not: test_sigkill_between_the_final_files_and_their_manifest_then_resume, and trial 2 in the soak)
FAST_TRIALS = (0, 3)
#: the slow test's trials: beside the fast three, a kill before the first checkpoint and again after the
#: restart; NINET_SOAK=1: three of each kind, 21 trials (≈ 10 CPU-minutes)
TRIALS = tuple(range(21)) if SOAK else (5,)


def test_sigkill_a_handful_of_times_then_resume_matches_an_uninterrupted_run(tmp_path, reference):
    for trial in FAST_TRIALS:
        run, log = run_with_kills(tmp_path / f"trial{trial}", _plans(trial))
        detail = f"trial {trial} {_plans(trial)}: {log.events}"
        assert log.kills >= 1, detail
        assert read_metadata(run / LAST)["step"] == STEPS, detail
        assert_same_weights(read_tensors(run / LAST), reference.weights)
        assert losses(run) == reference.losses, detail


@pytest.mark.slow
def test_sigkill_at_random_points_then_resume_matches_an_uninterrupted_run(tmp_path, reference):
    logs = []
    for trial in TRIALS:
        run, log = run_with_kills(tmp_path / f"trial{trial}", _plans(trial))
        logs.append(log)
        detail = f"trial {trial} {_plans(trial)}: {log.events}"
        assert read_metadata(run / LAST)["step"] == STEPS, detail
        assert_same_weights(read_tensors(run / LAST), reference.weights)
        assert losses(run) == reference.losses, detail
    summary = "; ".join(f"{i}: {', '.join(log.events)}" for i, log in zip(TRIALS, logs))
    assert sum(log.kills for log in logs) >= len(TRIALS), summary
    assert sum(log.resumed > 0 for log in logs) >= len(TRIALS) - (2 if SOAK else 1), f"most trials must resume from a checkpoint: {summary}"
    assert sum(log.refused for log in logs) >= 1, f"no kill landed before the first checkpoint: {summary}"
    assert sum(log.during_write for log in logs) >= (3 if SOAK else 1), f"too few kills landed during a checkpoint write: {summary}"
    print(f"{sum(log.kills for log in logs)} kills survived ({sum(log.during_write for log in logs)} mid-write): {summary}")


@pytest.mark.slow
def _checkpoint_step(run: Path) -> tuple[int, int]:
    """(training-state step, last.safetensors step)."""
    return load_training_state(run / STATE)["step"], read_metadata(run / LAST)["step"]


def _manifest_step(run: Path) -> int:
    """The newest step the manifest names (0 without a manifest)."""
    try:
        return json.loads((run / MANIFEST).read_text())["checkpoints"][0]["step"]
    except (OSError, ValueError, KeyError, IndexError):
        return 0


@pytest.mark.slow
def test_sigkill_between_the_final_files_and_their_manifest_then_resume(tmp_path, reference):
    """The narrowest window: the final step's weights and state are complete, its manifest is not."""
    for attempt in range(3):
        cwd = tmp_path / f"attempt{attempt}"
        run = cwd / "runs" / "run"
        proc = Proc(cwd, *fresh_args(cwd / "runs"))
        final = run / "checkpoints" / f"step-{STEPS:08d}.train.safetensors"
        unlisted = lambda final=final, run=run: final.exists() and _manifest_step(run) < STEPS
        assert _poll(proc, unlisted, "the final checkpoint's files before its manifest"), proc.stderr
        proc.popen.send_signal(signal.SIGKILL)
        proc.wait()
        if _manifest_step(run) == STEPS - 1:  # the kill landed before the manifest's rename
            break
    else:
        pytest.skip("could not land a kill inside the final manifest write")
    assert load_training_state(final)["step"] == STEPS  # the files of step STEPS are complete …
    code, _, err = run_ninet(cwd, "train", "--resume", str(run))  # … but only the manifest's step counts
    assert code == 0, err
    assert read_metadata(run / LAST)["step"] == STEPS and _manifest_step(run) == STEPS
    assert_same_weights(read_tensors(run / LAST), reference.weights)
    assert losses(run) == reference.losses


# --------------------------------------------------------------------------------------- SIGTERM
@pytest.mark.slow
def test_sigterm_checkpoints_the_last_completed_step_and_resumes_exactly(tmp_path, reference):
    run = tmp_path / "runs" / "run"
    proc = Proc(tmp_path, *fresh_args(tmp_path / "runs"))
    assert _poll(proc, lambda: len(train_rows(run)) >= 3, "step 3"), proc.stderr
    proc.popen.send_signal(signal.SIGTERM)
    code = proc.wait()
    assert code == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    completed = max(r["step"] for r in train_rows(run))
    assert 3 <= completed < STEPS, "the run should have stopped early"
    assert _checkpoint_step(run) == (completed, completed)
    printed = [line for line in proc.stdout.splitlines() if "ninet train --resume" in line]
    assert len(printed) == 1 and f"interrupted at step {completed}" in printed[0], proc.stdout
    command = printed[0][printed[0].index("ninet train --resume") :].split()
    assert Path(command[3]).resolve() == run.resolve()
    code, out, err = run_ninet(tmp_path, *command[1:])  # the command it printed
    assert code == 0, err
    assert f"{STEPS} steps" in out
    assert_same_weights(read_tensors(run / LAST), reference.weights)
    assert losses(run) == reference.losses


# --------------------------------------------------------------------------------- bad arguments
BAD = {
    "resume-not-a-run": (["train", "--resume", "not_a_run"], "not a ninet run folder"),
    "unknown-variant": (["train", *OPTIONS, "--variant", "nope"], "unknown variant 'nope'"),
    "crop-larger-than-images": (
        ["train", *OPTIONS, "--crop", "128x256", "--data", "synth:4@64x128"],
        "larger than its images",
    ),
    "missing-dataset": (["train", *OPTIONS, "--data", "sceneflow:/no/such"], "/no/such"),
}
_bad_results: dict[str, tuple[int, str, str, Path]] = {}


def _bad(case: str, tmp_path_factory) -> tuple[int, str, str, Path]:
    if case not in _bad_results:
        cwd = tmp_path_factory.mktemp(case)
        (cwd / "not_a_run").mkdir()
        args, _ = BAD[case]
        _bad_results[case] = (*run_ninet(cwd, *args, *([] if "--resume" in args else ["--steps", "2"])), cwd)
    return _bad_results[case]


@pytest.mark.slow
@pytest.mark.parametrize("case", list(BAD))
def test_bad_arguments_exit_2_with_an_error_line_and_no_traceback(case, tmp_path_factory):
    code, out, err, _ = _bad(case, tmp_path_factory)
    assert code == 2, (out, err)
    assert "Traceback" not in out + err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and BAD[case][1] in lines[0], err


@pytest.mark.slow
@pytest.mark.parametrize("case", [
    "resume-not-a-run", "unknown-variant",
    "crop-larger-than-images", "missing-dataset",
])  # fmt: skip
def test_bad_arguments_print_exactly_one_line(case, tmp_path_factory):
    code, _, err, _ = _bad(case, tmp_path_factory)
    assert code == 2
    assert len(err.splitlines()) == 1, repr(err)
