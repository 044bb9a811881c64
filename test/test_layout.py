"""
The package's shape: folders that are its layers, imports that go down, small units, no history.

Measured from the source as text (``ast``), so it runs without ROS.
"""

import ast
from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'rmlgs_ros'
LAYERS = ('core', 'nodes', 'report', 'supervisor')
TOP_MODULES = {'__init__.py', 'contract.py', 'conversions.py', 'lifecycle.py', 'demo.py',
               'sweep.py'}
MAX_NODE_CLASS = 250
MAX_FUNCTION = 60
MAX_LINES = 10591  # the size budget of rmlgs_ros/ plus scripts/ (wc -l): raise it only with
# the reason in CHANGELOG.rst
MAX_README = 200
HISTORY = re.compile(
    r'\b(first|second|third|fourth|fifth|sixth|seventh|eighth|last|this|previous|earlier|next)'
    r' (session|round)s?\b|\bsessions? \d|\bissues? #?\d|\bround \d|\bCI runs?\b', re.I)


def modules():
    """Yield (dotted name, path) of every module of the package."""
    for path in sorted(PACKAGE.rglob('*.py')):
        parts = path.relative_to(ROOT).with_suffix('').parts
        yield '.'.join(parts[:-1] if parts[-1] == '__init__' else parts), path


def imports(path: Path) -> set:
    """Return the package modules that ``path`` imports, anywhere in it."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith('rmlgs_ros'):
                found.add(node.module)
                found.update(f'{node.module}.{a.name}' for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith('rmlgs_ros'))
    return found


def graph() -> dict:
    """Return module -> the package modules it imports."""
    names = {name for name, _ in modules()}
    return {name: {m for m in imports(path) if m in names and m != name}
            for name, path in modules()}


def test_the_folders_are_the_layers():
    """The package holds its layers' folders and the few modules every layer shares."""
    assert {p.name for p in PACKAGE.glob('*.py')} <= TOP_MODULES
    for layer in LAYERS:
        assert (PACKAGE / layer / '__init__.py').is_file(), layer


@pytest.mark.parametrize('layer, never', [
    ('rmlgs_ros.core', ('rmlgs_ros.nodes', 'rmlgs_ros.supervisor', 'rmlgs_ros.report',
                        'rmlgs_ros.contract', 'rmlgs_ros.conversions', 'rmlgs_ros.lifecycle',
                        'rmlgs_ros.sweep', 'rmlgs_ros.demo')),
    ('rmlgs_ros.nodes', ('rmlgs_ros.supervisor', 'rmlgs_ros.sweep', 'rmlgs_ros.demo')),
    ('rmlgs_ros.report', ('rmlgs_ros.nodes', 'rmlgs_ros.supervisor', 'rmlgs_ros.sweep')),
])
def test_imports_go_down(layer, never):
    """Nothing in the core imports anything above it; the nodes never import the supervisor."""
    wrong = sorted((name, m) for name, deps in graph().items() if name.startswith(layer)
                   for m in deps if m.startswith(never))
    assert not wrong


def test_no_import_circle():
    """No module imports one that imports it back, however far round."""
    deps = graph()
    state = {}

    def visit(name, path):
        state[name] = 'open'
        for m in sorted(deps[name]):
            if state.get(m) == 'open':
                return path + [name, m]
            if m not in state:
                found = visit(m, path + [name])
                if found:
                    return found
        state[name] = 'done'
        return None
    for name in sorted(deps):
        if name not in state:
            assert visit(name, []) is None


def definitions():
    """Yield (path, node) of every class and function of the package."""
    for _, path in modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path, node


def length(node) -> int:
    """Return the lines a definition spans, its decorators included."""
    first = min([node.lineno] + [d.lineno for d in node.decorator_list])
    return node.end_lineno - first + 1


def test_node_classes_are_small():
    """No node class is over MAX_NODE_CLASS lines."""
    big = [(p.name, n.name, length(n)) for p, n in definitions()
           if isinstance(n, ast.ClassDef) and p.parent.name == 'nodes'
           and length(n) > MAX_NODE_CLASS]
    assert not big


def test_functions_are_small():
    """No function is over MAX_FUNCTION lines, but a figure's drawing."""
    big = [(p.name, n.name, length(n)) for p, n in definitions()
           if not isinstance(n, ast.ClassDef) and length(n) > MAX_FUNCTION
           and not (p.name == 'figures.py' and n.name.startswith('draw_'))]
    assert not big


def test_the_package_is_no_larger():
    """The package and its scripts end no larger than MAX_LINES lines."""
    files = [*PACKAGE.rglob('*.py'), *(p for p in (ROOT / 'scripts').iterdir() if p.is_file())]
    assert sum(len(p.read_text().splitlines()) for p in files) <= MAX_LINES


def test_the_readme_is_short():
    """The README is for a user: at most MAX_README lines."""
    assert len((ROOT / 'README.md').read_text().splitlines()) <= MAX_README


def project_files():
    """Yield every text file of the project that speaks to its users."""
    for folder in ('rmlgs_ros', 'scripts', 'test', 'config', 'docs', '.ci'):
        for path in sorted((ROOT / folder).rglob('*')):
            if path.is_file() and path.suffix not in ('.png', '.pyc', '.mcap'):
                yield path
    for name in ('README.md', 'CHANGELOG.rst', 'setup.py', 'setup.cfg', 'package.xml'):
        if (ROOT / name).exists():
            yield ROOT / name


def test_no_history_in_the_project():
    """No rounds of work, past CI runs or issue numbers: those belong in git and the changelog."""
    found = [f'{p.relative_to(ROOT)}:{i}: {m.group(0)}' for p in project_files()
             for i, line in enumerate(p.read_text(errors='replace').splitlines(), 1)
             for m in [HISTORY.search(line)] if m and p.name != 'test_layout.py']
    assert not found
