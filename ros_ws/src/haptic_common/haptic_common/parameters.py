"""A node's parameters from its spec (:mod:`haptic_common.parameter_spec`): declared with
descriptors, checked when set, applied after.

:class:`ParameterBinding` declares every parameter of the spec on the node, with a descriptor
that carries the description, the type, read-only, the range (``bounds<>``, so
``ros2 param describe`` shows it and rclpy refuses values outside it) and the choices
(``one_of<>``, as additional constraints). The start values (defaults, or what a parameter file
or ``-p`` gave) are checked against the spec at once: a bad one raises
:class:`InvalidParameterError` naming it, so a node never starts with a value its spec forbids.

At run time the two callbacks of rclpy split the work as generate_parameter_library does:
the *on-set* callback only validates (the spec's rules, then the node's own ``validate`` for
rules across parameters, e.g. a config the core refuses) and may refuse with a reason; the
*post-set* callback applies the accepted values (``apply``), which then cannot fail halfway.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from haptic_common.parameter_spec import (
    InvalidParameterError,
    NodeParameters,
    ParameterSpec,
)

__all__ = ['InvalidParameterError', 'ParameterBinding', 'descriptor']

_TYPES = {
    'bool': ParameterType.PARAMETER_BOOL,
    'int': ParameterType.PARAMETER_INTEGER,
    'double': ParameterType.PARAMETER_DOUBLE,
    'string': ParameterType.PARAMETER_STRING,
    'bool_array': ParameterType.PARAMETER_BOOL_ARRAY,
    'int_array': ParameterType.PARAMETER_INTEGER_ARRAY,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
}

Validate = Callable[[Mapping[str, Any], Mapping[str, Any]], 'str | None']
"""(all values after the change, the changed ones) -> reason to refuse, or None."""
Apply = Callable[[Mapping[str, Any]], Any]
"""(the changed values) -> None; runs after rclpy has stored them."""


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The rcl descriptor of a declared parameter."""
    desc = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type],
                               description=spec.description, read_only=spec.read_only,
                               additional_constraints=spec.constraints_text)
    bounds = spec.bounds
    if bounds is not None:
        low, high = bounds
        if spec.type == 'int':
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        elif spec.type == 'double':
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
    return desc


class ParameterBinding:
    """The parameters of ``spec`` on ``node`` (see the module docstring).

    ``default_overrides`` replaces declared defaults that depend on the installation: a value,
    or a function of the values declared so far (those parameters are declared last), e.g.
    the driver's current limit, read from the device file its ``device_config`` names.
    ``values`` is a copy of the current values, name -> value.
    """

    def __init__(
        self,
        node: Node,
        spec: NodeParameters,
        *,
        validate: Validate | None = None,
        apply: Apply | None = None,
        default_overrides: Mapping[str, Any] | None = None,
    ) -> None:
        self.spec = spec
        self._validate = validate
        self._apply = apply
        overrides = dict(default_overrides or {})
        derived = {name: f for name, f in overrides.items() if callable(f)}
        defaults = {**spec.defaults(), **overrides}
        self._values: dict[str, Any] = {}
        for name in [n for n in spec if n not in derived] + list(derived):
            value = derived[name](dict(self._values)) if name in derived else defaults[name]
            node.declare_parameter(name, list(value) if isinstance(value, tuple) else value,
                                   descriptor(spec[name]))
            self._values[name] = _plain(node.get_parameter(name).value)
        self._values = {name: self._values[name] for name in spec}  # the spec's order
        reason = spec.check(self._values)
        if reason is None and validate is not None:
            reason = validate(dict(self._values), dict(self._values))
        if reason is not None:
            raise InvalidParameterError(f'{node.get_name()}: {reason}')
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    @property
    def values(self) -> dict[str, Any]:
        return dict(self._values)

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def _ours(self, params: list[Parameter]) -> dict[str, Any]:
        return {p.name: _plain(p.value) for p in params if p.name in self.spec}

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        changed = self._ours(params)
        if not changed:
            return SetParametersResult(successful=True)
        reason = self.spec.check(changed)
        if reason is None and self._validate is not None:
            reason = self._validate({**self._values, **changed}, changed)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        changed = self._ours(params)
        if not changed:
            return
        self._values.update(changed)
        if self._apply is not None:
            self._apply(changed)


def _plain(value: Any) -> Any:
    """rclpy hands arrays out as array.array or list; the configs keep tuples."""
    if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
        return tuple(value)
    return value
