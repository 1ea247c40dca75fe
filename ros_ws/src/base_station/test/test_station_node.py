"""The base station node's ``strategy`` and ``fusion`` parameters are checked against their tables."""

from __future__ import annotations

import os
import random
import subprocess
import sys

import pytest

from base_station.strategies import STRATEGIES

pytestmark = pytest.mark.dds   # the nodes start DDS participants


def run_node(tmp_path, *params: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(tmp_path),
               ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)))
    args = [a for p in params for a in ('-p', p)]
    return subprocess.run([sys.executable, '-m', 'base_station.station_ros', '--ros-args', *args],
                          capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.parametrize('param, message', [
    ('strategy:=best', f"strategy: expected one of {list(STRATEGIES)}, got 'best'"),
    ('fusion:=mean', "fusion: expected one of ['gmf', 'amf', 'aa_merge', 'gmf_flood', 'scan_flood'], got 'mean'"),
])
def test_an_unknown_name_ends_the_node_as_a_bad_parameter_naming_the_table(tmp_path, param, message):
    res = run_node(tmp_path, param)
    assert res.returncode == 2, res.stderr
    assert f'base_station: bad parameter: {message}' in res.stderr
    assert 'Traceback' not in res.stderr
