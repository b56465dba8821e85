import resource

import pytest
import torch

from ninet.runtime import configure_cpu, usable_cores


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
    _faults_touching(nbytes)  # the heap grows once
    again = _faults_touching(nbytes)
    assert again < 0.05 * nbytes / 4096, f"{again} page faults re-touching a freed 24 MiB block"
