"""No import circle among the first-party modules: every package under ``ros_ws/src`` and the scripts.

Read from the source (``ast``), like ``tests/test_layers.py``, so an import inside a function (a
lazy import) counts as much as one at the top: a lazy import only hides a circle until the day
it runs first. Relative imports are resolved against the importing module's package.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Set, Tuple

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros_ws' / 'src'
SCRIPTS = ROOT / 'scripts'


def first_party_modules() -> Dict[str, Path]:
    """Dotted module name -> file, for every ament_python package ``ros_ws/src/<pkg>/<pkg>/`` and script."""
    modules = {}
    for init in sorted(SRC.glob('*/*/__init__.py')):
        package_dir = init.parent
        if package_dir.name != package_dir.parent.name:
            continue
        for path in sorted(package_dir.rglob('*.py')):
            parts = path.relative_to(package_dir.parent).with_suffix('').parts
            if parts[-1] == '__init__':
                parts = parts[:-1]
            modules['.'.join(parts)] = path
    for path in sorted(SCRIPTS.glob('*.py')):
        modules[path.stem] = path       # a script is run from scripts/: its siblings import by stem
    return modules


def _package_of(module: str, path: Path) -> str:
    return module if path.name == '__init__.py' else module.rpartition('.')[0]


def _resolve(node: ast.ImportFrom, module: str, path: Path) -> Optional[str]:
    """The absolute name ``from ... import`` reads from (None if it climbs above the top package)."""
    if node.level == 0:
        return node.module
    base = _package_of(module, path).split('.')
    if node.level - 1 > len(base) - 1 or not base[0]:
        return None
    base = base[:len(base) - (node.level - 1)]
    return '.'.join(base + ([node.module] if node.module else []))


def _first_party(name: str, modules: Dict[str, Path]) -> Optional[str]:
    """The longest first-party module that ``name`` is or lies in (``pkg.mod.attr`` -> ``pkg.mod``)."""
    parts = name.split('.')
    for k in range(len(parts), 0, -1):
        candidate = '.'.join(parts[:k])
        if candidate in modules:
            return candidate
    return None


def imports_of(module: str, path: Path, modules: Dict[str, Path]) -> Dict[str, int]:
    """First-party modules ``module`` imports anywhere in its file -> the line of the first such import."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: Dict[str, int] = {}

    def add(name: Optional[str], line: int) -> None:
        target = None if name is None else _first_party(name, modules)
        if target is not None and target != module:
            found.setdefault(target, line)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            source = _resolve(node, module, path)
            if source is None:
                continue
            for alias in node.names:
                # ``from pkg import mod`` imports the module pkg.mod; ``from mod import name`` reads mod
                sub = f'{source}.{alias.name}'
                add(sub if sub in modules else source, node.lineno)
    return found


def import_graph() -> Dict[str, Dict[str, int]]:
    """Module -> {imported first-party module: line}."""
    modules = first_party_modules()
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def cycles(graph: Dict[str, Dict[str, int]]) -> List[List[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    on_stack: Set[str] = set()
    found: List[List[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        # iterative depth-first search: the graph can be deeper than the recursion limit allows
        work: List[Tuple[str, Iterator[str]]] = [(v, iter(graph.get(v, ())))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(graph.get(child, ()))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _describe(component: List[str], graph: Dict[str, Dict[str, int]]) -> str:
    members = set(component)
    edges = [f'{a} -> {b} (line {line})' for a in component for b, line in sorted(graph[a].items()) if b in members]
    return '{' + ', '.join(component) + '}: ' + '; '.join(edges)


def test_the_graph_sees_every_package_and_script():
    graph = import_graph()
    for package in ('mtt_msgs_py', 'tracker_node', 'base_station', 'sim_world', 'mtt_bringup'):
        assert package in graph, package
    assert 'start_team' in graph and 'mtt_bringup.commands.start_team' in graph['start_team']
    assert 'base_station.graphs' in graph['base_station.branch_and_bound']   # ``from .graphs import ...``


def test_relative_and_lazy_imports_are_resolved(tmp_path):
    pkg = tmp_path / 'pkg'
    (pkg / 'sub').mkdir(parents=True)
    for name in ('__init__.py', 'b.py', 'c.py', 'sub/__init__.py', 'sub/d.py'):
        (pkg / name).write_text('')
    (pkg / 'sub' / 'a.py').write_text(
        'import pkg.b\n'
        'from ..c import thing\n'
        'def later():\n'
        '    from . import d\n'
        '    from .. import b, c\n'
        '    import os\n')
    modules = {'pkg': pkg / '__init__.py', 'pkg.b': pkg / 'b.py', 'pkg.c': pkg / 'c.py',
               'pkg.sub': pkg / 'sub' / '__init__.py', 'pkg.sub.a': pkg / 'sub' / 'a.py',
               'pkg.sub.d': pkg / 'sub' / 'd.py'}
    assert imports_of('pkg.sub.a', modules['pkg.sub.a'], modules) == {'pkg.b': 1, 'pkg.c': 2, 'pkg.sub.d': 4}
    (pkg / 'sub' / '__init__.py').write_text('from .d import x\nfrom . import a\n')
    assert imports_of('pkg.sub', modules['pkg.sub'], modules) == {'pkg.sub.d': 1, 'pkg.sub.a': 2}


def test_the_cycle_finder_finds_a_circle_through_a_lazy_import():
    graph = {'a': {'b': 1}, 'b': {'c': 2}, 'c': {'a': 9}, 'd': {'a': 1}}
    assert cycles(graph) == [['a', 'b', 'c']]
    assert cycles({'a': {'b': 1}, 'b': {}}) == []


def test_no_import_cycles():
    graph = import_graph()
    found = cycles(graph)
    assert not found, 'import cycles: ' + ' | '.join(_describe(c, graph) for c in found)
