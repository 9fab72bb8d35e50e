"""The launch file needs only the ``launch`` package (issue 16): no ``launch_ros``, whose import
needs ``composition_interfaces`` (not in the ros-jazzy wheels). ``launch`` itself is not in the
venv set-up either, so the file is checked as source here (README: how it was run)."""

import ast
from pathlib import Path

LAUNCH = Path(__file__).resolve().parents[1] / 'launch' / 'haptic.launch.py'
SRC = Path(__file__).resolve().parents[2]


def _imports(tree: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split('.')[0])
    return names


def test_launch_file_imports_launch_but_not_launch_ros():
    imports = _imports(ast.parse(LAUNCH.read_text()))
    assert 'launch' in imports
    assert 'launch_ros' not in imports and 'composition_interfaces' not in imports


def test_every_executable_the_launch_file_starts_is_an_entry_point():
    tree = ast.parse(LAUNCH.read_text())
    started = [(call.args[0].value, call.args[1].value) for call in ast.walk(tree)
               if isinstance(call, ast.Call) and getattr(call.func, 'id', '') == '_node']
    assert len(started) == 5  # driver, control, virtual_env, frontend_bridge, recorder
    for package, executable in started:
        setup = (SRC / package / 'setup.py').read_text()
        assert f"'{executable} = " in setup or f'"{executable} = ' in setup, (package, executable)
