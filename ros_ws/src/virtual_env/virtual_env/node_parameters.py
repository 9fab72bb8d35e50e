"""virtual_env_node's parameters as declared in ``virtual_env_node_parameters.yaml`` (ROS-free).

The one declaration of every parameter (type, default, description, range, read-only); the
core's frozen configs (:class:`renderer.Tool`, :class:`renderer.RenderSettings`,
:class:`drilling.CuttingModel`) take their defaults from it, the node declares it through
:class:`haptic_common.parameters.ParameterBinding`.
"""

from __future__ import annotations

from haptic_common.parameter_spec import NodeParameters

VIRTUAL_ENV_NODE_PARAMETERS = NodeParameters.from_package('virtual_env',
                                                         'virtual_env_node_parameters.yaml')
"""Every parameter of virtual_env_node."""
