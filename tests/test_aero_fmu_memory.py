"""Thousands of get/set/free FMU-state cycles must not grow the process (RSS, tracemalloc)."""
from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pytest

from test_aero_fmu_support import DT, FmuInstance, build_fmu, in_process_run, prescribed_state


def _rss_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


@pytest.mark.slow
def test_state_cycles_do_not_grow_memory(tmp_path_factory):
    fmu, vehicle = build_fmu(tmp_path_factory, "a")
    inst = FmuInstance(fmu)
    inst.initialize(prescribed_state(0))
    for n in range(20):  # a wake worth keeping: every leaked snapshot would be visible
        inst.step(n * DT, DT, prescribed_state(n + 1))
    slave = inst.slave

    def cycles(count: int, free: bool, step: bool) -> list:
        kept = []
        for i in range(count):
            state = slave.getFMUstate()
            if step:
                inst.step(20 * DT, DT, prescribed_state(21 + i % 3))
            slave.setFMUstate(state)
            if free:
                slave.freeFMUstate(state)
            else:
                kept.append(state)
        return kept

    cycles(100, free=True, step=True)  # warm-up: caches, allocator pools
    gc.collect()
    rss0 = _rss_bytes()
    tracemalloc.start()  # the FMU runs in this interpreter: its Python allocations are traced
    traced0 = tracemalloc.get_traced_memory()[0]
    cycles(10000, free=True, step=False)
    cycles(200, free=True, step=True)  # trial steps create new snapshots, all dropped again
    gc.collect()
    traced_growth = tracemalloc.get_traced_memory()[0] - traced0
    rss_growth = _rss_bytes() - rss0

    # Negative control: the same cycles without freeFMUstate must show up, or the
    # assertions above prove nothing.
    traced1 = tracemalloc.get_traced_memory()[0]
    kept = cycles(10000, free=False, step=False)
    control = tracemalloc.get_traced_memory()[0] - traced1
    for state in kept:
        slave.freeFMUstate(state)
    del kept
    gc.collect()
    traced_after_free = tracemalloc.get_traced_memory()[0] - traced1
    tracemalloc.stop()
    print(f"RSS growth {rss_growth} B; traced growth {traced_growth} B; control {control} B, "
          f"after freeing it {traced_after_free} B")

    assert control > 10000 * 200, f"control leak of 10000 states only {control} B"
    assert traced_growth < 0.01 * control, (traced_growth, control)
    assert traced_after_free < 0.01 * control, (traced_after_free, control)
    assert rss_growth < 2_000_000, rss_growth
    # and the FMU still computes the uninterrupted run's next step
    _, _, ref = in_process_run(vehicle, 21)
    assert np.array_equal(inst.step(20 * DT, DT, prescribed_state(21)), ref[21])
    inst.close()
