"""Every test that starts DDS participants runs in the ``dds`` group (one worker, one at a time).

``make test`` runs the suite on two pytest-xdist workers (``--dist loadgroup``); the root
``conftest.py`` puts a test in the group ``dds`` when it is marked ``dds`` or takes a domain
(``domain_id``, ``context``). A DDS test outside the group would run beside another one: it
would see the other's Fast DDS files in /dev/shm as its own leaks. Checked on the source
(``ast``): a test function whose body starts nodes, a team or rclpy must be in the group.
"""

from __future__ import annotations

import ast
import configparser
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: What, in a test's own source, starts DDS participants (in this process or a child).
DDS_STARTS = re.compile(r'ROS_DOMAIN_ID|\bdomain_id=|rclpy\.init\(|\bForkServer\(|\brun_in_process\(|'
                        r'\brun_process_per_node\(|\blaunch_run\(')
DDS_FIXTURES = {'domain_id', 'context'}


def _module_marked_dds(tree: ast.Module) -> bool:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == 'pytestmark' for t in node.targets):
            if 'dds' in ast.unparse(node.value):
                return True
    return False


def ungrouped_dds_tests(source: str) -> list:
    """Names of the test functions of ``source`` that start DDS participants outside the ``dds`` group."""
    tree = ast.parse(source)
    if _module_marked_dds(tree):
        return []
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or not node.name.startswith('test'):
            continue
        args = {a.arg for a in node.args.args + node.args.kwonlyargs}
        marked = any('dds' in ast.unparse(d) for d in node.decorator_list)
        if DDS_STARTS.search(ast.get_source_segment(source, node) or '') and not (args & DDS_FIXTURES or marked):
            out.append(node.name)
    return out


def _test_modules() -> list:
    ini = configparser.ConfigParser()
    ini.read(ROOT / 'pytest.ini')
    paths = ini['pytest']['testpaths'].split()
    return sorted(p for d in paths for p in (ROOT / d).rglob('test_*.py'))


def test_every_test_that_starts_dds_participants_is_in_the_dds_group():
    modules = _test_modules()
    assert len(modules) > 40
    missing = {str(p.relative_to(ROOT)): names for p in modules if (names := ungrouped_dds_tests(p.read_text()))}
    assert not missing, f'mark these dds (pytestmark = pytest.mark.dds) or give them domain_id: {missing}'


def test_the_check_finds_an_unmarked_dds_test_and_accepts_each_way_of_grouping_it():
    bare = ('import subprocess, sys\n'
            'def test_node(tmp_path):\n'
            "    subprocess.run([sys.executable, '-m', 'tracker_node.tracker_ros'], env={'ROS_DOMAIN" + "_ID': '7'})\n"
            'def test_pure():\n'
            '    assert 1 + 1 == 2\n')
    assert ungrouped_dds_tests(bare) == ['test_node']
    assert ungrouped_dds_tests(bare.replace('test_node(tmp_path)', 'test_node(tmp_path, domain_id)')) == []
    assert ungrouped_dds_tests('import pytest\npytestmark = pytest.mark.dds\n' + bare) == []
    assert ungrouped_dds_tests(bare.replace('def test_node', '@pytest.mark.dds\ndef test_node')) == []
