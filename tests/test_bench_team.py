"""scripts/bench_team.py: the CPU meter of the run's processes."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest


def test_the_cpu_meter_interpolates_and_keeps_what_an_exited_process_spent(load_script):
    bench = load_script('bench_team')
    meter = bench.CpuMeter()
    meter.samples = [(10.0, 1.0), (12.0, 3.0), (14.0, 3.0)]
    assert meter.between(11.0, 13.0) == pytest.approx(1.0)   # half of 2 s, then nothing
    assert meter.between(10.0, 14.0) == pytest.approx(2.0)
    assert meter.between(9.0, 12.0) is None                  # before the first sample
    assert meter.between(11.0, 15.0) is None                 # after the last

    busy = subprocess.Popen([sys.executable, '-c', 'import time\nt = time.process_time()\n'
                             'while time.process_time() - t < 0.6:\n    pass\ntime.sleep(1.0)\n'])
    meter = bench.CpuMeter()
    meter.sample([busy.pid])
    time.sleep(0.3)
    deadline = time.monotonic() + 30.0
    while (bench.process_cpu_s(busy.pid) or 0.0) < 0.6 and time.monotonic() < deadline:
        time.sleep(0.02)                         # until its busy part is done (then it sleeps)
    meter.sample([busy.pid])
    busy.wait()
    meter.sample([busy.pid])                     # gone: counts with its last value
    assert bench.process_cpu_s(busy.pid) is None
    first, during, after = (v for _, v in meter.samples)
    assert during - first == pytest.approx(0.6, abs=0.25)   # plus its start-up
    assert after == during


def test_process_cpu_time_grows_with_the_work_of_every_thread(load_script):
    bench = load_script('bench_team')
    before = bench.process_cpu_s(os.getpid())
    t = time.process_time()
    while time.process_time() - t < 0.3:
        pass
    after = bench.process_cpu_s(os.getpid())
    assert after - before == pytest.approx(time.process_time() - t, abs=0.05)
