"""yaml_text.safe_load: libyaml's parser, the same objects and errors as yaml.safe_load."""

from pathlib import Path

import pytest
import yaml

from haptic_common import yaml_text

SOURCE = Path(__file__).resolve().parents[2]  # ros_ws/src
SHIPPED = sorted(p for p in SOURCE.rglob('*.yaml') if '__pycache__' not in p.parts)


def test_libyaml_is_used_where_pyyaml_has_it():
    if not yaml.__with_libyaml__:
        pytest.skip('PyYAML built without libyaml')
    assert yaml_text.SafeLoader is yaml.CSafeLoader


def test_there_are_shipped_files_to_compare():
    # parameter files, scenes, device and user files, DDS-free configs of every package
    assert len(SHIPPED) >= 15
    assert any(p.name == 'control_node_parameters.yaml' for p in SHIPPED)


@pytest.mark.parametrize('path', SHIPPED, ids=lambda p: str(p.relative_to(SOURCE)))
def test_every_shipped_file_reads_as_with_pyyamls_own_parser(path):
    text = path.read_text(encoding='utf-8')
    assert yaml_text.safe_load(text) == yaml.safe_load(text)


def test_a_file_object_is_read_too(tmp_path):
    file = tmp_path / 'a.yaml'
    file.write_text('a: [1, 2.5, true, null]\n')
    with file.open() as stream:
        assert yaml_text.safe_load(stream) == {'a': [1, 2.5, True, None]}


@pytest.mark.parametrize('text', [
    'a: [1, 2\n',                          # unclosed flow sequence
    'a: 1\n  b: 2\n',                      # bad indentation
    '!!python/object:os.system {}\n',      # not in the safe schema: never constructed
    'a: !!python/name:os.system\n',
])
def test_bad_or_unsafe_input_is_a_yaml_error(text):
    with pytest.raises(yaml.YAMLError):
        yaml_text.safe_load(text)
