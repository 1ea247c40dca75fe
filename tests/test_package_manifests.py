"""Every ROS package's package.xml declares what its modules, launch files and tests import (for rosdep)."""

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
    'mcap_ros2': 'python3-mcap-ros2-support-pip',
    'rosbags': 'python3-rosbags-pip',
    'matplotlib': 'python3-matplotlib',
    'pandas': 'python3-pandas',
    'distributed': 'python3-distributed-pip',
    'tqdm': 'python3-tqdm',
    'pytest': 'python3-pytest',
}

#: Where a package's Python files live -> the dependency tags that may declare their imports.
FOLDERS = {
    '<package>': ('exec_depend', 'depend'),   # the Python package itself
    'launch': ('exec_depend', 'depend'),
    'test': ('test_depend', 'exec_depend', 'depend'),
}


def _files(package: str, folder: str) -> list:
    root = SRC / package / (package if folder == '<package>' else folder)
    return sorted(root.rglob('*.py')) if root.is_dir() else []


def _imported_top_levels(paths: list) -> set:
    names = set()
    for path in paths:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split('.')[0])
    return names


def _declared(package: str, tags: tuple) -> set:
    root = ET.parse(SRC / package / 'package.xml').getroot()
    return {e.text.strip() for tag in tags for e in root.iter(tag)}


def _missing(package: str, folder: str) -> list:
    paths = _files(package, folder)
    local = {p.stem for p in paths}   # a test folder's own helpers (conftest, ...)
    declared = _declared(package, FOLDERS[folder])
    missing = []
    for name in sorted(_imported_top_levels(paths)):
        if name in sys.stdlib_module_names or name in local or name in ('__future__', package):
            continue
        key = ROSDEP_KEYS.get(name, name)
        if key not in declared:
            missing.append(f'{name} (rosdep key {key!r}, imported in {folder}/)')
    return missing


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_declares_every_import(package):
    missing = [m for folder in FOLDERS for m in _missing(package, folder)]
    assert not missing, f'{package}/package.xml lacks: {", ".join(missing)}'


@pytest.mark.parametrize('package', [p for p in PACKAGES if _files(p, 'launch')])
def test_a_package_with_launch_files_depends_on_ros2_launch(package):
    assert 'ros2launch' in _declared(package, ('exec_depend', 'depend'))


def test_the_scan_reads_launch_and_test_folders():
    assert _files('mtt_bringup', 'launch') and _files('mtt_bringup', 'test')
    assert {'launch', 'launch_ros'} <= _imported_top_levels(_files('mtt_bringup', 'launch'))
    assert 'pytest' in _imported_top_levels(_files('mtt_bringup', 'test'))


@pytest.mark.parametrize('package', PACKAGES)
def test_the_build_backend_is_pinned_and_setup_py_uses_no_removed_option(package):
    import tomllib
    build = tomllib.loads((SRC / package / 'pyproject.toml').read_text())['build-system']
    assert build['build-backend'] == 'setuptools.build_meta'
    assert [r.split('==')[0] for r in build['requires']] == ['setuptools'] and '==' in build['requires'][0]
    setup = ast.parse((SRC / package / 'setup.py').read_text())
    options = {k.arg for node in ast.walk(setup) if isinstance(node, ast.Call) for k in node.keywords}
    assert 'tests_require' not in options        # setuptools dropped it: extras_require={'test': ...}
    assert 'include_package_data' not in options  # data is listed in package_data
