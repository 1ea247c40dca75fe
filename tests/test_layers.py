"""The packages' imports run one way, and `*_ros.py` names the nodes.

Layers, lowest first: the codec (``mtt_msgs_py``); the node runtime (``mtt_runtime``) beside the
algorithm cores (``tracker_node``, ``base_station``, ``sim_world``), which never import it; the
nodes (the cores' ``*_ros.py`` modules and the recorder package, which stands apart from the
cores like rosbag2); the bringup; the scripts.

Checked on the source (``ast``), so a lazy import inside a function counts as much as one at the
top: what a module may import is what its layer allows.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros_ws' / 'src'
CORES = ('tracker_node', 'base_station', 'sim_world')
PACKAGES = ('mtt_msgs_py', 'mtt_runtime') + CORES + ('mtt_recorder', 'mtt_bringup')

#: First-party packages the core modules (not ``*_ros.py``) of each package may import.
CORE_MAY_IMPORT = {
    'mtt_msgs_py': {'mtt_msgs_py'},
    'mtt_runtime': {'mtt_msgs_py', 'mtt_runtime'},
    'tracker_node': {'mtt_msgs_py', 'tracker_node'},
    'base_station': {'mtt_msgs_py', 'tracker_node', 'base_station'},   # the fusion rules' MISDP family
    'sim_world': {'mtt_msgs_py', 'sim_world'},
    'mtt_recorder': {'mtt_msgs_py', 'mtt_recorder'},
    'mtt_bringup': set(PACKAGES),
}
#: First-party packages the node modules (``*_ros.py``) of each package may import: the codec,
#: the runtime and the cores, never another node package or the bringup.
NODE_MAY_IMPORT = {
    **{core: {'mtt_msgs_py', 'mtt_runtime', *CORES} for core in CORES},
    'mtt_recorder': {'mtt_msgs_py', 'mtt_runtime', 'mtt_recorder'},
    'mtt_bringup': set(PACKAGES),
}
ROS_MODULES = ('rclpy', 'std_msgs', 'geometry_msgs', 'visualization_msgs', 'rosgraph_msgs', 'diagnostic_msgs', 'sensor_msgs',
               'builtin_interfaces', 'rcl_interfaces', 'rosidl_adapter')
#: The parts of rclpy the codec may import: serialisation and the QoS types (``Duration`` is the
#: type of a profile's lease and deadline fields).
CODEC_RCLPY = ('rclpy.serialization', 'rclpy.qos', 'rclpy.duration')


def _modules(package: str):
    for path in sorted((SRC / package / package).rglob('*.py')):
        yield path, ast.parse(path.read_text(), filename=str(path))


def _imports(tree: ast.AST) -> set:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _defines_node(tree: ast.AST) -> bool:
    """A class whose base is rclpy's ``Node`` or another ``*Node`` of the team."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            for base in node.bases:
                name = base.id if isinstance(base, ast.Name) else getattr(base, 'attr', '')
                if name == 'Node' or name.endswith('Node') and name != 'FakeNode':
                    return True
    return False


@pytest.mark.parametrize('package', PACKAGES)
def test_imports_run_one_way(package):
    wrong = []
    for path, tree in _modules(package):
        is_node = path.stem.endswith('_ros')
        for name in _imports(tree):
            top = name.split('.')[0]
            if top not in PACKAGES:
                continue
            if top == 'mtt_bringup' and package != 'mtt_bringup':
                wrong.append(f'{path.name} imports {name} (the bringup is the top layer)')
            elif top not in (NODE_MAY_IMPORT if is_node else CORE_MAY_IMPORT)[package]:
                wrong.append(f"{path.name} ({'a node' if is_node else 'a core module'}) imports {name}")
            elif not is_node and name.endswith('_ros') and package != 'mtt_bringup':
                wrong.append(f'{path.name} (a core module) imports the node module {name}')
    assert not wrong, '; '.join(wrong)


def test_every_package_has_a_layer():
    assert sorted(PACKAGES) == sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())


@pytest.mark.parametrize('package', ('tracker_node', 'base_station', 'sim_world'))
def test_core_modules_do_not_import_ros(package):
    wrong = [f'{path.name} imports {name}' for path, tree in _modules(package) if not path.stem.endswith('_ros')
             for name in _imports(tree) if name.split('.')[0] in ROS_MODULES]
    assert not wrong, '; '.join(wrong)


def test_the_codec_imports_of_ros_only_messages_serialisation_and_qos():
    """``mtt_msgs_py`` is the codec: message types, ``rclpy.serialization`` and the QoS types; no
    node, executor, context, clock or parameter machinery of rclpy."""
    wrong = []
    for path, tree in _modules('mtt_msgs_py'):
        for name in _imports(tree):
            top = name.split('.')[0]
            if top == 'rclpy':
                if not any(name == m or name.startswith(m + '.') for m in CODEC_RCLPY):
                    wrong.append(f'{path.name} imports {name}')
            elif top in ROS_MODULES and not (name == f'{top}.msg' or name.startswith(f'{top}.msg.')):
                wrong.append(f'{path.name} imports {name} (only message types of {top})')
    assert not wrong, '; '.join(wrong)


@pytest.mark.parametrize('package', PACKAGES)
def test_a_module_defines_a_node_exactly_when_its_name_ends_in_ros(package):
    wrong = []
    for path, tree in _modules(package):
        if _defines_node(tree) != path.stem.endswith('_ros'):
            wrong.append(f"{path.relative_to(SRC)} {'defines' if _defines_node(tree) else 'does not define'} a node")
    assert not wrong, '; '.join(wrong)


def test_scripts_are_thin_entry_points():
    """The scripts users run call a package's ``main``; the logic lives in the packages."""
    for name in ('start_team', 'simulate', 'inspect_bag'):
        tree = ast.parse((ROOT / 'scripts' / f'{name}.py').read_text())
        assert f'mtt_bringup.commands.{name}' in _imports(tree), name
        assert not [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))], name
