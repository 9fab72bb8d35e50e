"""Parameter specs in generate_parameter_library's schema: reading, rules, typed configs."""

from dataclasses import FrozenInstanceError, dataclass

import pytest

from haptic_common.parameter_spec import (
    InvalidParameterError,
    NodeParameters,
    ParameterSpecError,
    config_from,
    spec_defaults,
)

SPEC = """
demo_node:
  gain:
    type: double
    default_value: 1          # an int in YAML is a double here
    description: 'A/A, a gain'
    validation:
      bounds<>: [0.0, 5.0]
  mode:
    type: string
    default_value: 'fast'
    description: 'how'
    read_only: true
    validation:
      one_of<>: [[fast, slow]]
  count:
    type: int
    default_value: 3
    description: 'how many'
    validation:
      gt<>: [0]
  names:
    type: string_array
    default_value: [a, b]
    description: 'names'
    validation:
      unique<>: null
  udp:
    port:
      type: int
      default_value: 47801
      description: 'port'
      validation:
        bounds<>: [1, 65535]
"""


@pytest.fixture(scope='module')
def spec():
    return NodeParameters.from_text(SPEC, 'demo.yaml')


def test_leaves_nested_names_and_types(spec):
    assert spec.node == 'demo_node'
    assert list(spec) == ['gain', 'mode', 'count', 'names', 'udp.port']
    assert spec['gain'].default == 1.0 and isinstance(spec['gain'].default, float)
    assert spec['names'].default == ('a', 'b')
    assert spec['mode'].read_only and spec['mode'].choices == ('fast', 'slow')
    assert spec['udp.port'].bounds == (1, 65535)
    assert spec['mode'].constraints_text == 'one of: fast, slow'
    assert spec['count'].constraints_text == '> 0'


@pytest.mark.parametrize(('name', 'value', 'needle'), [
    ('gain', 5.5, 'within [0.0, 5.0]'),
    ('gain', float('nan'), 'finite'),
    ('gain', 'x', 'type double'),
    ('mode', 'warp', "unknown mode 'warp' (expected one of: fast, slow)"),
    ('count', 0, 'must be > 0'),
    ('count', True, 'type int'),
    ('names', ('a', 'a'), 'duplicates'),
])
def test_rules(spec, name, value, needle):
    assert needle in spec[name].check(value)


def test_good_values_pass(spec):
    assert spec.check({'gain': 5, 'mode': 'slow', 'count': 1, 'names': ['x'],
                       'udp.port': 1}) is None
    assert 'not a parameter' in spec.check({'gian': 1.0})


@pytest.mark.parametrize(('text', 'needle'), [
    ('n:\n  a: {type: double, description: d}\n', 'needs a default_value'),
    ('n:\n  a: {type: float, default_value: 1.0, description: d}\n', "type 'float'"),
    ('n:\n  a: {type: int, default_value: 9, description: d, validation: {bounds<>: [0, 5]}}\n',
     'breaks its own validation'),
    ('n:\n  a: {type: int, default_value: 1, description: d, validation: {size_gt<>: [1]}}\n',
     "validator 'size_gt<>' not supported"),
    ('n:\n  a: {type: int, default_value: 1}\n', 'needs a description'),
    ('n:\n  a: {type: int, default_value: 1, description: d, colour: red}\n', 'unknown key'),
    ('a: 1\nb: 2\n', 'exactly one root key'),
])
def test_schema_errors_name_file_and_parameter(text, needle):
    with pytest.raises(ParameterSpecError, match='bad.yaml') as err:
        NodeParameters.from_text(text, 'bad.yaml')
    assert needle in str(err.value)


def test_spec_defaults_and_config_from(spec):
    @dataclass(frozen=True)
    @spec_defaults(spec, prefix='udp.')
    class Udp:
        port: int

    @dataclass(frozen=True)
    @spec_defaults(spec)
    class Config:
        gain: float
        mode: str
        names: tuple
        udp: Udp
        internal: int = 7  # not a parameter: keeps its own default

    default = Config()
    assert (default.gain, default.mode, default.udp.port, default.internal) == (1.0, 'fast',
                                                                               47801, 7)
    built = config_from(Config, {'gain': 2, 'mode': 'slow', 'names': ['q'], 'udp.port': 9})
    assert built == Config(2.0, 'slow', ('q',), Udp(9))
    assert isinstance(built.gain, float)
    with pytest.raises(FrozenInstanceError):
        built.gain = 3.0
    assert config_from(Config, {}) == Config()  # the declared defaults

    @dataclass(frozen=True)
    class Bare:
        gain: float

    with pytest.raises(InvalidParameterError, match='no value for gain'):
        config_from(Bare, {})


def test_spec_defaults_refuses_drift(spec):
    with pytest.raises(ParameterSpecError, match='no default and no parameter gian'):
        @spec_defaults(spec)
        class Typo:
            gian: float

    with pytest.raises(ParameterSpecError, match='default given twice'):
        @spec_defaults(spec)
        class Twice:
            gain: float = 2.0

    with pytest.raises(ParameterSpecError, match='is a double'):
        @spec_defaults(spec)
        class WrongType:
            gain: int
