"""Shared fixtures: every test that touches DDS gets localhost-only discovery and its own domain."""

from __future__ import annotations

import dataclasses
import os
import random
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / 'scripts'

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


@pytest.fixture
def domain_id() -> int:
    """A ROS domain id for this test alone (tests of one session never share one)."""
    used = domain_id.used  # type: ignore[attr-defined]
    rng = random.SystemRandom()
    while True:
        d = rng.randint(1, 101)
        if d not in used:
            used.add(d)
            return d


@pytest.fixture
def context(domain_id):
    """An rclpy context of its own on the test's domain, shut down afterwards."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.shutdown(context=ctx)


domain_id.used = set()  # type: ignore[attr-defined]


def scenario_with_events(events, preset: str = 'default', **sections):
    """The preset scenario with an explicit degradation list ``[(step, robot), ...]``."""
    from mtt_bringup.scenario import load_scenario
    sc = load_scenario(None, preset=preset)
    deg = dataclasses.replace(sc.degradation, mode='list' if events else 'none',
                              events=tuple(tuple(e) for e in events))
    sc = dataclasses.replace(sc, degradation=deg)
    for name, changes in sections.items():
        sc = dataclasses.replace(sc, **{name: dataclasses.replace(getattr(sc, name), **changes)})
    return sc


def run_script(name: str, *args: str, timeout: float = 600, env=None):
    """Run ``scripts/<name>`` as a user would; return the CompletedProcess."""
    import subprocess
    return subprocess.run([sys.executable, str(SCRIPTS / name), *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=str(ROOT))


#: The repository's scripts folder (benchmarks and command-line tools).
SCRIPTS = Path(__file__).resolve().parents[1] / 'scripts'


def load_script_module(name: str):
    """``scripts/<name>.py`` imported as a module (a fresh copy each call)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f'{name}.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def load_script():
    """:func:`load_script_module` as a fixture: ``load_script('bench_team')``."""
    return load_script_module


@pytest.fixture
def make_scenario():
    """:func:`scenario_with_events` as a fixture."""
    return scenario_with_events


@pytest.fixture
def script():
    """:func:`run_script` as a fixture."""
    return run_script


def shm_in_use() -> set:
    """Names of the /dev/shm files some live process maps or holds open."""
    names = set()
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            for line in Path(f'/proc/{pid}/maps').read_text().splitlines():
                if '/dev/shm/' in line:
                    names.add(line.split('/dev/shm/', 1)[1].strip())
            for fd in os.listdir(f'/proc/{pid}/fd'):
                target = os.readlink(f'/proc/{pid}/fd/{fd}')
                if target.startswith('/dev/shm/'):
                    names.add(target[len('/dev/shm/'):])
        except OSError:
            continue
    return names


def _leaked_shm(before: set) -> set:
    """Fast DDS segments and ports created since ``before`` that no live process holds (the
    semaphores a killed participant leaves are Fast DDS's to reuse)."""
    new = {f for f in set(os.listdir('/dev/shm')) - before if 'fastrtps' in f and not f.startswith('sem.')}
    return new - shm_in_use()


@pytest.fixture
def leaked_shm():
    """``leaked_shm(before)``: the Fast DDS files created since ``before`` that no live process holds."""
    return _leaked_shm
