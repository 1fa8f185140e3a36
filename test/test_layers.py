"""
The import graph is part of the contract (DESIGN, Layout).

``cli`` > ``nodes`` > ``bag`` > ``interface`` > ``core``; ``bag``, ``interface`` and
``core`` never import rclpy at import, and the offline verbs run where importing rclpy fails.
"""

import ast
import json
import pathlib
import subprocess
import sys
import textwrap

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'pneu_teleop'
TOP_LEVEL = {'cli', 'cli_bag', 'cli_run', 'cli_tune', 'graph_run', 'paper', 'plotting',
             'processes', 'runs', 'share', '__main__', 'faults', 'hosts', 'graph_hosts',
             'link_relay', 'interrupt'}
# what each package may import of pneu_teleop; the modules beside the packages sit where
# they are used: runs (a run's samples, scored) under bag, the rest at the top
ALLOWED = {
    'core': {'core'},
    'interface': {'core', 'interface'},
    'bag': {'core', 'interface', 'bag', 'runs'},
    'nodes': {'core', 'interface', 'bag', 'nodes', 'runs'},
    'runs': {'core', 'interface'},
}
NO_RCLPY = ('core', 'interface', 'bag', 'runs')


def _layer(path):
    parts = path.relative_to(PACKAGE).with_suffix('').parts
    return parts[0] if len(parts) > 1 else parts[0]


def _imports(path):
    """Yield (line, imported module) for every import, relative ones made absolute."""
    package = ['pneu_teleop'] + list(path.relative_to(PACKAGE).parent.parts)
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                yield node.lineno, '.'.join(base + ([node.module] if node.module else []))
            else:
                yield node.lineno, node.module or ''


def _module_level_imports(path):
    tree = ast.parse(path.read_text(encoding='utf-8'))
    for node in tree.body:
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level:
            yield node.lineno, node.module or ''


MODULES = sorted(PACKAGE.rglob('*.py'))


@pytest.mark.parametrize('path', MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_upward_import(path):
    layer = _layer(path)
    allowed = ALLOWED.get(layer)
    if allowed is None:
        return  # the top level may import everything
    for line, module in _imports(path):
        parts = module.split('.')
        if parts[0] != 'pneu_teleop' or len(parts) < 2:
            continue
        assert parts[1] in allowed, f'{path.relative_to(ROOT)}:{line}: {layer} imports {module}'


@pytest.mark.parametrize('path', [p for p in MODULES if _layer(p) in NO_RCLPY],
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_lower_layers_never_import_rclpy_at_import(path):
    for line, module in _module_level_imports(path):
        assert module.split('.')[0] != 'rclpy', f'{path.relative_to(ROOT)}:{line}: {module}'


def test_the_layer_table_covers_every_module():
    layers = {_layer(path) for path in MODULES}
    assert layers <= set(ALLOWED) | TOP_LEVEL | {'__init__'}, layers


BLOCKER = textwrap.dedent("""
    import importlib.abc
    import sys

    class NoRclpy(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == 'rclpy' or name.startswith('rclpy.'):
                raise ImportError(f'rclpy is blocked in this test ({name})')
            return None

    sys.meta_path.insert(0, NoRclpy())
    from pneu_teleop.cli import main
    code = main(sys.argv[1:])
    assert 'rclpy' not in sys.modules
    raise SystemExit(code)
""")


def _offline(args, cwd):
    return subprocess.run([sys.executable, '-c', BLOCKER, *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_offline_verbs_run_without_rclpy(tmp_path):
    scenario = str(ROOT / 'config' / 'paper' / 'adaptive_predictive_step.yaml')
    short = ['--set', 'master_reference.duration=0.6']
    bag = tmp_path / 'offline_bag'
    other = tmp_path / 'other_bag'
    steps = [
        ['simulate', scenario, *short, '--json'],
        ['simulate', scenario, *short, '--record', str(bag)],
        ['simulate', str(bag), '--json'],
        ['simulate', scenario, *short, '--set', 'controller.c1=15.0', '--record', str(other)],
        ['analyze', str(bag), '--json'],
        ['compare', str(bag), str(other), '--json'],
        ['recover', str(bag)],
        ['sweep', scenario, *short, '--grid', 'controller.c1=15.0,25.0', '--json',
         '--workers', '1'],
        ['paper', '--out', str(tmp_path / 'paper'), '--workers', '1'],
    ]
    for args in steps:
        done = _offline(args, ROOT)
        assert done.returncode == 0, (args, done.stderr[-2000:])
        if '--json' in args:
            json.loads(done.stdout)
    assert (tmp_path / 'paper' / 'table2.md').exists()
