import pytest

from ninet.predict import memory


@pytest.mark.parametrize("height, width, multiplier, measured_gb", [
    (576, 960, 0.25, 0.612),    # benchmarks/README.md: lite arl-ndp bf16, memory added by one predict call
    (1152, 1920, 0.25, 1.892),
    (2000, 3000, 1.0, 10.6),    # full arl-ndp, peak RSS (the model included)
])  # fmt: skip
def test_the_estimate_is_within_15_percent_of_the_measurements(height, width, multiplier, measured_gb):
    estimate = memory.forward_bytes(height, width, multiplier) / 1e9
    assert estimate == pytest.approx(measured_gb, rel=0.15)


def test_the_rate_interpolates_between_lite_and_full():
    assert memory.bytes_per_megapixel(0.25) == pytest.approx(0.8e9)
    assert memory.bytes_per_megapixel(1.0) == pytest.approx(1.8e9)
    assert memory.bytes_per_megapixel(0.125) < memory.bytes_per_megapixel(0.25) < memory.bytes_per_megapixel(0.5)


def test_available_memory_is_meminfo_or_unknown(tmp_path):
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24683540 kB\nMemFree:        19651544 kB\nMemAvailable:   23674668 kB\n")
    assert memory._meminfo_available(str(meminfo)) == 23674668 * 1024
    assert memory._meminfo_available(str(tmp_path / "missing")) is None
    meminfo.write_text("MemTotal: 1 kB\n")  # an old kernel without MemAvailable
    assert memory._meminfo_available(str(meminfo)) is None


def test_gigabytes():
    assert memory.gigabytes(12.34e9) == "12.3 GB" and memory.gigabytes(0.612e9) == "0.61 GB" and memory.gigabytes(35e6) == "35 MB"


@pytest.mark.parametrize("radius, measured_gb", [
    (0, 2.188),   # the bundled model with --set band_sgm_radius=0, fp32: memory added by one predict call
    (24, 2.963),  # the bundled model (band_sgm_radius 24, with its left-right check)
])  # fmt: skip
def test_the_estimate_with_the_band_match_is_within_15_percent_of_the_measurements(radius, measured_gb):
    estimate = (memory.forward_bytes(1152, 1920, 0.25, band_radius=radius) + memory.full_size_bytes(1152, 1920)) / 1e9
    assert estimate == pytest.approx(measured_gb, rel=0.15)


def test_the_band_match_costs_its_own_rate_where_it_exceeds_the_network():
    mpx = 1152 * 1920 / 1e6
    band = memory.BAND_BYTES_PER_PX + memory.BAND_BYTES_PER_PX_PER_CANDIDATE * 49  # r = 24: 49 candidates
    assert memory.forward_bytes(1152, 1920, 0.25, band_radius=24) == pytest.approx(memory.FIXED_BYTES + mpx * band * 1e6)
    assert memory.forward_bytes(1152, 1920, 1.0, band_radius=4) == memory.forward_bytes(1152, 1920, 1.0)  # full width: the network's
    assert memory.band_bytes_per_megapixel(0) == 0.0
