"""Long runs: thousands of instantiate ... free cycles, including fmi2FreeInstance after
refused calls (fmi2Error) and discarded steps, leave the resident set size flat.

The cycles are those of ``tests/fuzz/lifecycle.py`` (five kinds in turn). The full 10,000
cycles on the H2 plant are ``benchmarks/reliability_fuzz.py``; heap errors and leaks at byte
level are caught by the fuzzer under LeakSanitizer and valgrind (``test_fmi_fuzz.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import fmu_models as M
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "fuzz"))
import lifecycle as L  # noqa: E402

if not Path("/proc/self/statm").exists():  # pragma: no cover - Linux CI only
    pytest.fail("the leak tests read the RSS from /proc/self/statm (Linux)")

# One malloc'd block of 32 bytes lost per cycle is 31 KiB per 1000 cycles: the bound sits
# well below it and well above the measured noise (one 4 KiB page over the run).
MAX_SLOPE = 8.0     # KiB per 1000 cycles
MAX_GROWTH = 64     # KiB over the measured cycles


def test_5000_cycles_of_the_quarter_car_leave_rss_flat():
    r = M.built_fmus()["quarter_car"]
    counts, samples = L.cycles(r.fmu, L.extract(r.fmu), 5000)
    slope = L.slope_kib_per_1000(samples)
    growth = samples[-1][1] - samples[0][1]
    print(f"quarter car: {counts} RSS {samples[0][1]} -> {samples[-1][1]} KiB, "
          f"slope {slope:.2f} KiB/1000 cycles")
    assert counts["cycles"] == 5200 and counts["error"] == 2080 and counts["discard"] == 1040
    assert slope < MAX_SLOPE and growth < MAX_GROWTH, (slope, growth, samples)


def test_h2_plant_cycles_free_after_error_and_discard(built_fmus):
    fmu = built_fmus["H2Road"]
    counts, samples = L.cycles(fmu, L.extract(fmu), 250, warmup=50, every=50)
    growth = samples[-1][1] - samples[0][1]
    print(f"H2Road: {counts} RSS {samples[0][1]} -> {samples[-1][1]} KiB")
    assert counts["error"] == 120 and counts["discard"] == 60
    assert growth < MAX_GROWTH, samples
