"""The workspace's structural rules (README, architecture), checked on the source tree.

* numba code only in ``_*kernels.py`` modules, all with the one set of options
  (``haptic_common.jit.JIT_OPTIONS``);
* no package imports another package's private modules;
* no import cycles in haptic_model (type-only imports under ``TYPE_CHECKING``);
* each package's setup.py installs only its own folder (no ``../``), and
  ``colcon build --packages-select <pkg>`` works from a copy of the package's folder plus the
  folders of the packages it declares (system test: runs colcon).
"""

from __future__ import annotations

import ast
from pathlib import Path
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

SRC = Path(__file__).resolve().parents[1] / 'ros_ws' / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())


def _modules(package: str, with_tests: bool = False):
    folders = [SRC / package / package] + ([SRC / package / 'test'] if with_tests else [])
    for folder in folders:
        if folder.is_dir():
            yield from sorted(folder.rglob('*.py'))


def _imports(path: Path, *, type_checking: bool = True):
    """(module imported, line) of every import in ``path``; without ``type_checking`` the
    imports under ``if TYPE_CHECKING:`` are left out."""
    tree = ast.parse(path.read_text(encoding='utf-8'))
    skipped = set()
    if not type_checking:
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and 'TYPE_CHECKING' in ast.unparse(node.test):
                skipped.update(id(n) for n in ast.walk(node))
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, node.lineno
            for alias in node.names:
                yield f'{node.module}.{alias.name}', node.lineno


def _dependencies(package: str) -> set[str]:
    root = ET.parse(SRC / package / 'package.xml').getroot()
    tags = ('depend', 'exec_depend', 'build_depend', 'test_depend')
    return {e.text for tag in tags for e in root.iter(tag) if e.text in PACKAGES}


NUMBA_IMPORT_SETUP = SRC / 'haptic_common' / 'haptic_common' / 'startup.py'
"""The one module besides the kernels that imports numba: it sets up numba's import (what a
node process leaves out of it), and compiles nothing."""


@pytest.mark.parametrize('package', PACKAGES)
def test_numba_only_in_kernel_modules_with_the_shared_options(package):
    for path in _modules(package):
        uses_numba = any(name.split('.')[0] == 'numba' for name, _ in _imports(path))
        if path == NUMBA_IMPORT_SETUP:
            assert 'njit' not in path.read_text(encoding='utf-8')
            continue
        if not path.name.endswith('kernels.py'):
            assert not uses_numba, f'{path}: numba outside a _*kernels.py module'
            continue
        text = path.read_text(encoding='utf-8')
        for line in text.splitlines():
            if 'njit(' in line and not line.lstrip().startswith('#'):
                assert 'JIT' in line, f'{path}: {line.strip()} (use haptic_common.jit)'


@pytest.mark.parametrize('package', PACKAGES)
def test_no_rclpy_log_throttle_in_node_code(package):
    """rclpy's ``throttle_duration_sec`` inspects its caller on every call, printed or not
    (~0.8 ms): a flood of bad input took a core of the driver's SCHED_FIFO thread so. Node
    code throttles with haptic_common.log_throttle.ThrottledLog, which decides first."""
    for path in _modules(package):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Call):
                keys = {k.arg for k in node.keywords} & {'throttle_duration_sec', 'skip_first'}
                assert not keys, f'{path}:{node.lineno}: {keys} (use haptic_common.log_throttle)'


@pytest.mark.parametrize('package', PACKAGES)
def test_no_private_imports_across_packages(package):
    for path in _modules(package, with_tests=True):
        for name, line in _imports(path):
            parts = name.split('.')
            if parts[0] in PACKAGES and parts[0] != package:
                private = [p for p in parts[1:] if p.startswith('_') and p != '__init__']
                assert not private, f'{path}:{line} imports {name}, private to {parts[0]}'


def test_no_import_cycles_in_haptic_model():
    graph = {}
    for path in _modules('haptic_model'):
        graph[path.stem] = {name.split('.')[1] for name, _ in
                            _imports(path, type_checking=False)
                            if name.startswith('haptic_model.')} - {path.stem}
    done, active = set(), []

    def visit(module):
        if module in active:
            cycle = active[active.index(module):] + [module]
            raise AssertionError(f"import cycle: {' -> '.join(cycle)}")
        if module in done or module not in graph:
            return
        active.append(module)
        for dep in sorted(graph[module]):
            visit(dep)
        active.pop()
        done.add(module)

    for module in sorted(graph):
        visit(module)


@pytest.mark.parametrize('package', PACKAGES)
def test_setup_installs_only_the_package_folder(package):
    text = (SRC / package / 'setup.py').read_text(encoding='utf-8')
    assert '..' not in text, f'{package}/setup.py reaches outside the package folder'


# What each package must install from its own folder (beyond code and package.xml).
SHIPPED = {
    'haptic_model': ['share/haptic_model/config/device.yaml',
                     'share/haptic_model/config/user.yaml'],
    'haptic_driver': ['share/haptic_driver/config/driver.yaml', 'lib/haptic_driver/driver_node'],
    'haptic_control': ['lib/haptic_control/control_node'],
    'haptic_tools': ['lib/haptic_tools/recorder_node'],
    'virtual_env': ['share/virtual_env/scenes/tooth.yaml', 'share/virtual_env/meshes/molar.stl',
                    'lib/virtual_env/virtual_env_node'],
    'haptic_bringup': ['share/haptic_bringup/config/user_session.yaml',
                       'share/haptic_bringup/launch/haptic.launch.py'],
    'haptic_common': ['share/haptic_common/package.xml'],
}
SPECS = {'haptic_control': 'control_node_parameters.yaml',
         'haptic_driver': 'driver_node_parameters.yaml',
         'virtual_env': 'virtual_env_node_parameters.yaml',
         'haptic_tools': 'recorder_node_parameters.yaml'}


@pytest.mark.system
@pytest.mark.parametrize('package', PACKAGES)
def test_package_builds_from_a_copy_of_its_folder(package, tmp_path):
    colcon = shutil.which('colcon') or str(Path(sys.executable).parent / 'colcon')
    if not Path(colcon).exists():
        pytest.skip('colcon not installed')
    wanted, todo = {package}, [package]
    while todo:  # the package and everything it declares, transitively
        for dep in _dependencies(todo.pop()) - wanted:
            wanted.add(dep)
            todo.append(dep)
    for name in wanted:
        shutil.copytree(SRC / name, tmp_path / 'src' / name,
                        ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
    result = subprocess.run(
        [colcon, '--log-base', str(tmp_path / 'log'), 'build', '--base-paths',
         str(tmp_path / 'src'), '--build-base', str(tmp_path / 'build'), '--install-base',
         str(tmp_path / 'install'), '--packages-select', package],
        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    install = tmp_path / 'install' / package
    for relative in SHIPPED.get(package, ()):
        assert (install / relative).is_file(), f'{package} did not install {relative}'
    if package in SPECS:
        assert list(install.rglob(SPECS[package])), f'{package} did not install its spec'


def test_readme_parameter_tables_name_declared_parameters():
    """The README's tables summarise the specs: every name in them must be declared."""
    import re

    from haptic_common.parameter_spec import NodeParameters

    readme = (SRC.parents[1] / 'README.md').read_text(encoding='utf-8')
    specs = {'driver_node': SRC / 'haptic_driver/haptic_driver/driver_node_parameters.yaml',
             'control_node': SRC / 'haptic_control/haptic_control/control_node_parameters.yaml',
             'virtual_env_node': SRC / 'virtual_env/virtual_env/virtual_env_node_parameters.yaml'}
    for node, path in specs.items():
        declared = NodeParameters.from_yaml(path)
        section = readme.split(f'**{node}**', 1)[1].split('\n\n', 2)[1]
        rows = [line for line in section.splitlines() if line.startswith('| `')]
        assert rows, node
        for row in rows:
            for name in re.findall(r'`([a-z_.]+)`', row.split('|')[1]):
                assert name in declared, f'README names {node} parameter {name!r}'
