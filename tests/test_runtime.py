import resource

import pytest
import torch

from ninet.errors import ConfigError
from ninet import runtime
from ninet.runtime import configure_cpu, resolve_device, resolve_precision, usable_cores


def _faults_touching(nbytes: int) -> int:
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    buffer = torch.empty(nbytes, dtype=torch.uint8)
    buffer.fill_(1)  # first touch of every page
    del buffer
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def test_threads_default_to_the_usable_cores_and_can_be_set():
    previous = torch.get_num_threads()
    try:
        assert configure_cpu().threads == usable_cores() == torch.get_num_threads()
        assert configure_cpu(1).threads == 1 == torch.get_num_threads()
    finally:
        torch.set_num_threads(previous)


def test_tuned_malloc_reuses_freed_blocks_instead_of_faulting_them_in_again():
    settings = configure_cpu(torch.get_num_threads())
    if not settings.malloc_tuned:
        pytest.skip("not glibc: malloc thresholds cannot be tuned")
    nbytes = 24 * 1024 * 1024  # 6144 pages of 4 KiB: above glibc's default mmap threshold
    # untuned, every touch of a block this size is a fresh mmap and faults all 6144 pages in; tuned, the
    # freed block stays in the heap and is reused (torch's aligned allocations may land beside it now and
    # then, which faults once more, so at least one of the re-touches must be nearly free)
    counts = [_faults_touching(nbytes) for _ in range(5)]
    assert min(counts[1:]) < 0.05 * nbytes / 4096, f"page faults per touch of a freed 24 MiB block: {counts}"


@pytest.mark.parametrize("name", ["fp8", "xyz", "FP32", ""])
def test_unknown_precisions_are_refused_not_run_as_fp16(name):
    with pytest.raises(ConfigError, match="unknown precision; choose auto, fp32, bf16, fp16"):
        resolve_precision(name, torch.device("cpu"))


def test_precisions_resolve():
    cpu = torch.device("cpu")
    assert resolve_precision("fp32", cpu) == "fp32" and resolve_precision("bf16", cpu) == "bf16"
    assert resolve_precision("auto", cpu) in ("bf16", "fp32")
    with pytest.raises(ConfigError, match="fp16 needs CUDA"):
        resolve_precision("fp16", cpu)


@pytest.mark.parametrize("name", ["tpu", "cuda:x", "cpu:0", "gpu"])
def test_unknown_devices_are_refused(name):
    with pytest.raises(ConfigError, match=f"--device {name}: unknown device"):
        resolve_device(name)


def test_devices_resolve():
    assert resolve_device("cpu") == torch.device("cpu") and resolve_device("CPU") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            resolve_device("cuda:0")
    else:
        with pytest.raises(ConfigError, match="no such CUDA device"):
            resolve_device(f"cuda:{torch.cuda.device_count()}")


def test_zero_threads_is_refused():
    with pytest.raises(ConfigError, match="--threads 0"):
        configure_cpu(0)


def test_native_bf16_is_read_from_the_cpu_flags_not_from_onednn_emulation(monkeypatch):
    onednn = bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    plain_avx512 = frozenset({"sse2", "avx2", "avx512f", "avx512bw", "avx512vl"})
    monkeypatch.setattr(runtime, "cpu_flags", lambda: plain_avx512)
    assert runtime.cpu_has_bf16() is False  # oneDNN emulates bf16 there, ~3× slower than fp32
    assert resolve_precision("auto", torch.device("cpu")) == "fp32"
    for native in ("amx_bf16", "avx512_bf16"):
        monkeypatch.setattr(runtime, "cpu_flags", lambda: plain_avx512 | {native})
        assert runtime.cpu_has_bf16() is onednn
    monkeypatch.setattr(runtime, "cpu_flags", lambda: None)  # flags unreadable: oneDNN's answer
    assert runtime.cpu_has_bf16() is onednn


def test_cpu_flags_are_read_from_proc_cpuinfo():
    import pathlib

    info = pathlib.Path("/proc/cpuinfo")
    if not info.exists():
        pytest.skip("no /proc/cpuinfo")
    line = next((l for l in info.read_text().splitlines() if l.split(":")[0].strip() in ("flags", "Features")), None)
    if line is None:
        pytest.skip("/proc/cpuinfo lists no flags")
    assert runtime.cpu_flags() == frozenset(line.partition(":")[2].split())
