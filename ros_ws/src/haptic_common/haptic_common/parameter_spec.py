"""A node's parameters, declared once in YAML, in generate_parameter_library's schema (ROS-free).

One file per node is the single source of every parameter: type, default, description,
read-only, validation. The schema is generate_parameter_library's (PickNikRobotics), so that a
user with a system ROS install could generate a parameter library from the same file::

    control_node:                 # root key: the node (generate_parameter_library: namespace)
      kp:                         # a leaf: a mapping with a 'type'
        type: double
        default_value: 0.3
        description: 'A/A, proportional gain of the current PI'
        validation:
          bounds<>: [0.0, 5.0]
      udp:                        # a mapping without 'type': a nested name, udp.board_port
        board_port:
          type: int
          ...

Supported here: the types ``bool``, ``int``, ``double``, ``string`` and their ``*_array``
forms; ``default_value``, ``description``, ``read_only``, ``additional_constraints``; the
validators ``bounds<>``, ``gt<>``, ``gt_eq<>``, ``lt<>``, ``lt_eq<>``, ``one_of<>``,
``not_empty<>``, ``subset_of<>``, ``unique<>``. Anything else is refused with an error that
names the file and the parameter, rather than silently ignored.

:func:`spec_defaults` gives a frozen dataclass its field defaults from a spec, so that a
ROS-free core (e.g. the controller's config) and the node share the one declaration;
:func:`config_from` builds such a dataclass from parameter values. The ROS side (declaring,
descriptors, the set callbacks) is :mod:`haptic_common.parameters`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
import importlib.resources
import math
from pathlib import Path
import typing
from typing import Any, TypeVar

import yaml

from . import yaml_text

SCALAR_TYPES: dict[str, type] = {'bool': bool, 'int': int, 'double': float, 'string': str}
TYPES = (*SCALAR_TYPES, *(f'{name}_array' for name in SCALAR_TYPES))
VALIDATORS = ('bounds<>', 'gt<>', 'gt_eq<>', 'lt<>', 'lt_eq<>', 'one_of<>', 'not_empty<>',
              'subset_of<>', 'unique<>')
_LEAF_KEYS = {'type', 'default_value', 'description', 'read_only', 'validation',
              'additional_constraints'}


class ParameterSpecError(ValueError):
    """A parameter spec file breaks the schema (the message names file and parameter)."""


class InvalidParameterError(ValueError):
    """A parameter value breaks its spec (the message names the parameter and the rule)."""


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter."""

    name: str
    """Full name, dots between namespaces (``udp.board_port``)."""
    type: str
    default: Any
    description: str
    read_only: bool = False
    validation: Mapping[str, tuple] = None  # type: ignore[assignment]
    additional_constraints: str = ''

    @property
    def bounds(self) -> tuple[float, float] | None:
        """The inclusive [low, high] range (``bounds<>``, or a ``gt_eq<>``/``lt_eq<>`` pair)."""
        rules = self.validation
        if 'bounds<>' in rules:
            low, high = rules['bounds<>']
            return low, high
        if 'gt_eq<>' in rules and 'lt_eq<>' in rules:
            return rules['gt_eq<>'][0], rules['lt_eq<>'][0]
        return None

    @property
    def choices(self) -> tuple | None:
        """The allowed values of ``one_of<>``, or None."""
        rule = self.validation.get('one_of<>')
        return tuple(rule[0]) if rule else None

    @property
    def constraints_text(self) -> str:
        """What ``ros2 param describe`` shows as additional constraints."""
        parts = [self.additional_constraints] if self.additional_constraints else []
        if self.choices is not None:
            parts.append('one of: ' + ', '.join(str(c) for c in self.choices))
        for rule, args in self.validation.items():
            if rule in ('gt<>', 'lt<>'):
                parts.append(f"{'>' if rule == 'gt<>' else '<'} {args[0]}")
        return '; '.join(parts)

    def check(self, value: Any) -> str | None:
        """Why ``value`` is not allowed, or None when it is."""
        if not _has_type(value, self.type):
            return f'{self.name} must be of type {self.type}, got {value!r}'
        rules = self.validation
        name = self.name
        if self.type in ('int', 'double'):
            if isinstance(value, float) and not math.isfinite(value):
                return f'{name} must be finite, got {value}'
            if 'bounds<>' in rules:
                low, high = rules['bounds<>']
                if not low <= value <= high:
                    return f'{name} must be within [{low}, {high}], got {value}'
            for rule, test, word in (('gt<>', lambda v, b: v > b, '>'),
                                     ('gt_eq<>', lambda v, b: v >= b, '>='),
                                     ('lt<>', lambda v, b: v < b, '<'),
                                     ('lt_eq<>', lambda v, b: v <= b, '<=')):
                if rule in rules and not test(value, rules[rule][0]):
                    return f'{name} must be {word} {rules[rule][0]}, got {value}'
        choices = self.choices
        if choices is not None and value not in choices:
            return (f"unknown {name} {value!r} (expected one of: "
                    f"{', '.join(str(c) for c in choices)})")
        if 'not_empty<>' in rules and len(value) == 0:
            return f'{name} must not be empty'
        if 'unique<>' in rules and len(set(value)) != len(value):
            return f'{name} must not contain duplicates, got {list(value)}'
        if 'subset_of<>' in rules:
            allowed = rules['subset_of<>'][0]
            extra = [v for v in value if v not in allowed]
            if extra:
                return f'{name}: {extra} not among {list(allowed)}'
        return None


@dataclass(frozen=True)
class NodeParameters:
    """Every parameter of one node, as declared in its spec file."""

    node: str
    """The root key of the file (the node's name)."""
    source: str
    parameters: Mapping[str, ParameterSpec]

    @classmethod
    def from_yaml(cls, path: str | Path) -> NodeParameters:
        path = Path(path)
        try:
            text = path.read_text(encoding='utf-8')
        except OSError as exc:
            raise ParameterSpecError(f'{path}: {exc}') from exc
        return cls.from_text(text, str(path))

    @classmethod
    def from_package(cls, package: str, filename: str) -> NodeParameters:
        """A spec file shipped inside the Python package ``package`` (package data)."""
        resource = importlib.resources.files(package) / filename
        return cls.from_text(resource.read_text(encoding='utf-8'), f'{package}/{filename}')

    @classmethod
    def from_text(cls, text: str, source: str = '<text>') -> NodeParameters:
        try:
            data = yaml_text.safe_load(text)
        except yaml.YAMLError as exc:
            raise ParameterSpecError(f'{source}: not YAML: {exc}') from exc
        if not isinstance(data, dict) or len(data) != 1:
            raise ParameterSpecError(f'{source}: needs exactly one root key (the node)')
        (node, tree), = data.items()
        if not isinstance(tree, dict):
            raise ParameterSpecError(f'{source}: {node} must map parameter names')
        parameters: dict[str, ParameterSpec] = {}
        _collect(tree, '', source, parameters)
        return cls(str(node), source, parameters)

    def __getitem__(self, name: str) -> ParameterSpec:
        return self.parameters[name]

    def __contains__(self, name: object) -> bool:
        return name in self.parameters

    def __iter__(self):
        return iter(self.parameters)

    def defaults(self) -> dict[str, Any]:
        return {name: spec.default for name, spec in self.parameters.items()}

    def check(self, values: Mapping[str, Any]) -> str | None:
        """The first reason why one of ``values`` (name -> value) is not allowed, or None."""
        for name, value in values.items():
            spec = self.parameters.get(name)
            if spec is None:
                return f'{name} is not a parameter of {self.node}'
            reason = spec.check(value)
            if reason is not None:
                return reason
        return None


def _collect(tree: dict, prefix: str, source: str, out: dict[str, ParameterSpec]) -> None:
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if not isinstance(value, dict):
            raise ParameterSpecError(f'{source}: {name} must be a mapping')
        if 'type' in value:
            out[name] = _leaf(name, value, source)
        else:
            _collect(value, f'{name}.', source, out)


def _leaf(name: str, data: dict, source: str) -> ParameterSpec:
    where = f'{source}: {name}'
    unknown = set(data) - _LEAF_KEYS
    if unknown:
        raise ParameterSpecError(f'{where}: unknown key(s) {sorted(unknown)}')
    kind = data['type']
    if kind not in TYPES:
        raise ParameterSpecError(f'{where}: type {kind!r} not supported (one of {TYPES})')
    if 'default_value' not in data:
        raise ParameterSpecError(f'{where}: needs a default_value (every parameter has one)')
    default = _coerce(data['default_value'], kind)
    if not _has_type(default, kind):
        hint = ' (YAML reads 1e-9 as a string: write 1.0e-9)' if isinstance(default, str) else ''
        raise ParameterSpecError(f'{where}: default_value {default!r} is not a {kind}{hint}')
    validation = {}
    for rule, args in (data.get('validation') or {}).items():
        if rule not in VALIDATORS:
            raise ParameterSpecError(f'{where}: validator {rule!r} not supported '
                                     f'(one of {", ".join(VALIDATORS)})')
        if args is None:
            args = []
        validation[rule] = tuple(args) if isinstance(args, list) else (args,)
    if 'bounds<>' in validation and len(validation['bounds<>']) != 2:
        raise ParameterSpecError(f'{where}: bounds<> takes [lower, upper]')
    for rule in ('bounds<>', 'gt<>', 'gt_eq<>', 'lt<>', 'lt_eq<>'):
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                   for v in validation.get(rule, ())):
            raise ParameterSpecError(f'{where}: {rule} takes numbers, got '
                                     f'{list(validation[rule])} (write 1.0e-9, not 1e-9)')
    spec = ParameterSpec(
        name=name, type=kind, default=default,
        description=str(data.get('description', '')).strip(),
        read_only=bool(data.get('read_only', False)),
        validation=validation,
        additional_constraints=str(data.get('additional_constraints', '')),
    )
    reason = spec.check(default)
    if reason is not None:
        raise ParameterSpecError(f'{where}: default_value breaks its own validation: {reason}')
    if not spec.description:
        raise ParameterSpecError(f'{where}: needs a description')
    return spec


def _coerce(value: Any, kind: str) -> Any:
    """YAML reads 1 as int: a double parameter's default 1 is 1.0; arrays become tuples."""
    if kind == 'double' and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind == 'double_array' and isinstance(value, list):
        return tuple(float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                     for v in value)
    if kind.endswith('_array') and isinstance(value, list):
        return tuple(value)
    return value


def _has_type(value: Any, kind: str) -> bool:
    if kind.endswith('_array'):
        element = SCALAR_TYPES[kind[:-len('_array')]]
        return isinstance(value, (list, tuple)) and all(_has_type_scalar(v, element)
                                                        for v in value)
    return _has_type_scalar(value, SCALAR_TYPES[kind])


def _has_type_scalar(value: Any, python_type: type) -> bool:
    if python_type is not bool and isinstance(value, bool):
        return False
    if python_type is float:
        return isinstance(value, (float, int))
    return isinstance(value, python_type)


# -- typed, frozen configs ----------------------------------------------------------------------

_ANNOTATION_TYPES = {'bool': bool, 'int': int, 'double': float, 'string': str}
T = TypeVar('T')


def spec_defaults(spec: NodeParameters, prefix: str = '') -> Callable[[type[T]], type[T]]:
    """Class decorator, applied before ``@dataclass``: the default of each annotated field
    that the spec declares (as ``<prefix><field>``) is the spec's ``default_value``; a field
    typed with another dataclass defaults to that one's defaults. A field the spec does not
    declare keeps its own default (it is not a parameter); a field with a default of its own
    *and* in the spec, a field with no default from anywhere, or a type that differs from
    the spec's raise ParameterSpecError -- the two cannot drift apart::

        @dataclass(frozen=True)
        @spec_defaults(CONTROL_NODE)
        class ControllerConfig:
            kp: float
    """

    def decorate(cls: type[T]) -> type[T]:
        hints = typing.get_type_hints(cls)
        for name in cls.__annotations__:
            hint = hints[name]
            full = f'{prefix}{name}'
            own = name in cls.__dict__
            if is_dataclass(hint) and not own:
                setattr(cls, name, field(default_factory=hint))
                continue
            if full not in spec:
                if not own:
                    raise ParameterSpecError(f'{cls.__name__}.{name}: no default and no '
                                             f'parameter {full} in {spec.source}')
                continue
            if own:
                raise ParameterSpecError(f'{cls.__name__}.{name}: default given twice (here '
                                         f'and as {full} in {spec.source})')
            parameter = spec[full]
            expected = _ANNOTATION_TYPES.get(parameter.type, tuple)
            if (typing.get_origin(hint) or hint) is not expected:
                raise ParameterSpecError(f'{cls.__name__}.{name} is {hint}, but {full} in '
                                         f'{spec.source} is a {parameter.type}')
            setattr(cls, name, parameter.default)
        return cls

    return decorate


def config_from(cls: type[T], values: Mapping[str, Any], prefix: str = '') -> T:
    """A ``cls`` (a dataclass) with each field from ``values[<prefix><field>]``; a field typed
    with a dataclass is built from the names under ``<prefix><field>.``."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in fields(cls):
        hint = hints[f.name]
        full = f'{prefix}{f.name}'
        if is_dataclass(hint):
            kwargs[f.name] = config_from(hint, values, f'{full}.')
        elif full in values:
            value = values[full]
            if hint is float:
                value = float(value)
            elif isinstance(value, list):
                value = tuple(value)  # frozen: arrays become tuples
            kwargs[f.name] = value
        elif f.default is MISSING:
            raise InvalidParameterError(f'no value for {full}')
    return cls(**kwargs)
