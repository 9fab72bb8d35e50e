import pytest

from haptic_model.errors import ConfigError
from haptic_model.yaml_files import read_yaml


def test_reads_a_mapping(tmp_path):
    f = tmp_path / 'a.yaml'
    f.write_text('mass: 0.135\n')
    assert read_yaml(f, 'device description') == {'mass': 0.135}


def test_missing_file_names_the_file_and_what_it_holds(tmp_path):
    with pytest.raises(ConfigError, match=r'nope\.yaml: cannot read calibration'):
        read_yaml(tmp_path / 'nope.yaml', 'calibration')


def test_bad_yaml_names_the_file(tmp_path):
    f = tmp_path / 'bad.yaml'
    f.write_text('a: [1, 2\n')
    with pytest.raises(ConfigError, match=r'bad\.yaml: not valid YAML'):
        read_yaml(f, 'calibration')
