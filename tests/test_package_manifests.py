"""Every ROS package's package.xml declares what its modules import (rosdep installs from it)."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / 'ros_ws' / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())

#: rosdep keys of the third-party Python modules the packages import.
ROSDEP_KEYS = {
    'numpy': 'python3-numpy',
    'numba': 'python3-numba',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'cvxpy': 'python3-cvxpy',
    'clarabel': 'python3-clarabel-pip',
    'mcap': 'python3-mcap-pip',
    'matplotlib': 'python3-matplotlib',
    'pandas': 'python3-pandas',
    'distributed': 'python3-distributed-pip',
    'tqdm': 'python3-tqdm',
}


def _imported_top_levels(package: str) -> set:
    names = set()
    for path in (SRC / package / package).rglob('*.py'):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split('.')[0])
    return names


def _exec_depends(package: str) -> set:
    root = ET.parse(SRC / package / 'package.xml').getroot()
    return {e.text.strip() for tag in ('exec_depend', 'depend') for e in root.iter(tag)}


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_declares_every_import(package):
    declared = _exec_depends(package)
    missing = []
    for name in sorted(_imported_top_levels(package)):
        if name in sys.stdlib_module_names or name == '__future__' or name == package:
            continue
        key = ROSDEP_KEYS.get(name, name)
        if key not in declared:
            missing.append(f'{name} (rosdep key {key!r})')
    assert not missing, f'{package}/package.xml lacks: {", ".join(missing)}'
