"""package_file: the installed share first, else the package's own source folder, else an error
that names where it looked."""

import sys

import pytest

from haptic_common.paths import PackageFileNotFoundError, package_file


@pytest.fixture
def source_package(tmp_path, monkeypatch):
    """A package folder as in ros_ws/src: package.xml, the Python package, config/."""
    folder = tmp_path / 'demo_pkg'
    (folder / 'demo_pkg').mkdir(parents=True)
    (folder / 'demo_pkg' / '__init__.py').write_text('')
    (folder / 'package.xml').write_text('<package/>')
    (folder / 'config').mkdir()
    (folder / 'config' / 'x.yaml').write_text('a: 1\n')
    monkeypatch.syspath_prepend(str(folder))
    yield folder
    sys.modules.pop('demo_pkg', None)


def test_installed_share_is_found():
    path = package_file('haptic_common', 'package.xml')
    assert path.is_file() and 'haptic_common' in str(path)


def test_source_folder_without_an_install(source_package):
    assert package_file('demo_pkg', 'config', 'x.yaml') == source_package / 'config' / 'x.yaml'


def test_missing_file_names_the_places(source_package):
    with pytest.raises(PackageFileNotFoundError, match='demo_pkg ships no config/y.yaml') as err:
        package_file('demo_pkg', 'config', 'y.yaml')
    assert str(source_package / 'config' / 'y.yaml') in str(err.value)
    assert isinstance(err.value, FileNotFoundError)


def test_unknown_package():
    with pytest.raises(PackageFileNotFoundError, match='neither installed nor importable'):
        package_file('no_such_package_here', 'config', 'x.yaml')
