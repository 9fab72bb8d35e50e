"""The bridge's service requests and client-published inputs: JSON in, typed values out.

ROS-free. Every parser takes the raw payload bytes a WebSocket client sent and returns a small
immutable value, or raises :class:`RequestError` naming the problem (the bridge answers the
call with it as a ``serviceCallFailure`` and keeps running). The JSON schemas advertised with
each service are here too, so the contract lives in one place (docs/interfaces.md lists it).
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
import re
from typing import Any

STRATEGIES = ('open_loop', 'computed_torque', 'computed_torque_pi')
RESET_TARGETS = ('proxy', 'tool', 'all')
RECORDING_ACTIONS = ('start', 'stop')
RECORDING_FORMATS = ('mcap', 'rosbag2')
_NAME = re.compile(r'^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$')
MAX_BURR_SPEED_RPM = 400000.0  # dental turbines reach ~400 000 rpm


class RequestError(ValueError):
    """A request or client message is malformed or out of range (the message says how)."""


@dataclass(frozen=True)
class SelectScene:
    scene: str  # a shipped scene name (wall, tooth) or a YAML path on the bridge's machine


@dataclass(frozen=True)
class SetStrategy:
    strategy: str


@dataclass(frozen=True)
class Reset:
    target: str  # proxy: virtual_env forgets its proxy; tool: the hand target goes home


@dataclass(frozen=True)
class Recording:
    action: str  # start | stop
    format: str = 'mcap'  # mcap: the bridge's channels; rosbag2: every topic, recorder_node
    name: str = ''  # file/folder name under recording_dir; '' = a time stamp


@dataclass(frozen=True)
class Drill:
    enabled: bool | None = None
    burr_speed_rpm: float | None = None


@dataclass(frozen=True)
class HandTarget:
    """A TCP pose the simulated hand should move to (base frame, m, quaternion x y z w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] | None  # None: keep the orientation


def _object(payload: bytes, what: str) -> dict[str, Any]:
    try:
        data = json.loads(payload.decode('utf-8') if payload else '{}')
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RequestError(f'{what}: the request must be a JSON object ({exc})') from exc
    if not isinstance(data, dict):
        raise RequestError(f'{what}: the request must be a JSON object, got {data!r}')
    return data


def _only(data: dict, allowed: set[str], what: str) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise RequestError(f'{what}: unknown field(s) {unknown} (known: {sorted(allowed)})')


def _choice(data: dict, key: str, choices: tuple[str, ...], what: str,
            default: str | None = None) -> str:
    value = data.get(key, default)
    if value is None:
        raise RequestError(f"{what}: missing '{key}' (one of {', '.join(choices)})")
    if value not in choices:
        raise RequestError(f"{what}: '{key}' must be one of {', '.join(choices)}, got {value!r}")
    return value


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise RequestError(f'{what} must be a finite number, got {value!r}')
    return float(value)


def parse_select_scene(payload: bytes) -> SelectScene:
    data = _object(payload, 'select_scene')
    _only(data, {'scene'}, 'select_scene')
    scene = data.get('scene')
    if not isinstance(scene, str) or not scene.strip():
        raise RequestError(f"select_scene: 'scene' must be a non-empty string, got {scene!r}")
    return SelectScene(scene.strip())


def parse_set_strategy(payload: bytes) -> SetStrategy:
    data = _object(payload, 'set_strategy')
    _only(data, {'strategy'}, 'set_strategy')
    return SetStrategy(_choice(data, 'strategy', STRATEGIES, 'set_strategy'))


def parse_reset(payload: bytes) -> Reset:
    data = _object(payload, 'reset')
    _only(data, {'target'}, 'reset')
    return Reset(_choice(data, 'target', RESET_TARGETS, 'reset'))


def parse_recording(payload: bytes) -> Recording:
    data = _object(payload, 'recording')
    _only(data, {'action', 'format', 'name'}, 'recording')
    action = _choice(data, 'action', RECORDING_ACTIONS, 'recording')
    fmt = _choice(data, 'format', RECORDING_FORMATS, 'recording', default='mcap')
    name = data.get('name', '')
    if not isinstance(name, str) or (name and not _NAME.match(name)):
        raise RequestError("recording: 'name' must be 1-64 letters, digits, '_', '.' or '-' "
                           f'(a name under recording_dir, not a path), got {name!r}')
    return Recording(action, fmt, name)


def parse_drill(payload: bytes) -> Drill:
    data = _object(payload, 'drill')
    _only(data, {'enabled', 'burr_speed_rpm'}, 'drill')
    enabled = data.get('enabled')
    if enabled is not None and not isinstance(enabled, bool):
        raise RequestError(f"drill: 'enabled' must be true or false, got {enabled!r}")
    speed = data.get('burr_speed_rpm')
    if speed is not None:
        speed = _number(speed, "drill: 'burr_speed_rpm'")
        if not 0.0 <= speed <= MAX_BURR_SPEED_RPM:
            raise RequestError(f"drill: 'burr_speed_rpm' must be in [0, {MAX_BURR_SPEED_RPM:g}]"
                               f', got {speed:g}')
    if enabled is None and speed is None:
        raise RequestError("drill: give 'enabled' and/or 'burr_speed_rpm'")
    return Drill(enabled, speed)


def _xyz(data: Any, keys: str, what: str) -> tuple[float, ...]:
    if not isinstance(data, dict):
        raise RequestError(f'{what} must be an object with {", ".join(keys)}, got {data!r}')
    missing = [k for k in keys if k not in data]
    if missing:
        raise RequestError(f'{what}: missing {", ".join(missing)}')
    return tuple(_number(data[k], f'{what}.{k}') for k in keys)


def parse_hand_target(payload: bytes, frame_id: str = 'base') -> HandTarget:
    """``sim/hand_target`` as a client publishes it in JSON: a geometry_msgs/PoseStamped
    (``{"header": {"frame_id": "base"}, "pose": {"position": {...}, "orientation": {...}}}``)
    or a foxglove.PoseInFrame (``{"frame_id": "base", "pose": {...}}``). The orientation may
    be left out (the hand keeps its orientation); the frame must be ``frame_id`` (or empty)."""
    data = _object(payload, 'sim/hand_target')
    frame = data.get('frame_id')
    header = data.get('header')
    if isinstance(header, dict):
        frame = header.get('frame_id', frame)
    if frame not in (None, '', frame_id):
        raise RequestError(f"sim/hand_target: frame_id must be '{frame_id}', got {frame!r}")
    pose = data.get('pose')
    if not isinstance(pose, dict):
        raise RequestError("sim/hand_target: missing 'pose' {position, orientation}")
    position = _xyz(pose.get('position'), 'xyz', 'sim/hand_target pose.position')
    orientation = None
    if pose.get('orientation') is not None:
        orientation = _xyz(pose['orientation'], 'xyzw', 'sim/hand_target pose.orientation')
        norm = math.sqrt(sum(v * v for v in orientation))
        if norm < 1e-6:
            raise RequestError('sim/hand_target: the orientation quaternion is zero')
        orientation = tuple(v / norm for v in orientation)
    return HandTarget(position, orientation)  # type: ignore[arg-type]


def parse_hand_grip(payload: bytes) -> float:
    """``sim/hand_grip`` in JSON as a std_msgs/Float64: ``{"data": 0.8}``, in [0, 1]."""
    data = _object(payload, 'sim/hand_grip')
    _only(data, {'data'}, 'sim/hand_grip')
    if 'data' not in data:
        raise RequestError("sim/hand_grip: missing 'data' (grip 0 released .. 1 firm)")
    grip = _number(data['data'], 'sim/hand_grip data')
    if not 0.0 <= grip <= 1.0:
        raise RequestError(f'sim/hand_grip: data must be in [0, 1], got {grip:g}')
    return grip


def _enum(values: tuple[str, ...]) -> dict:
    return {'type': 'string', 'enum': list(values)}


# JSON schemas of the service requests (advertised with the services).
REQUEST_SCHEMAS: dict[str, dict] = {
    'select_scene': {'type': 'object', 'required': ['scene'], 'additionalProperties': False,
                     'properties': {'scene': {'type': 'string', 'description':
                                              'shipped scene name (wall, tooth) or YAML path'}}},
    'set_strategy': {'type': 'object', 'required': ['strategy'], 'additionalProperties': False,
                     'properties': {'strategy': _enum(STRATEGIES)}},
    'reset': {'type': 'object', 'required': ['target'], 'additionalProperties': False,
              'properties': {'target': _enum(RESET_TARGETS)}},
    'recording': {'type': 'object', 'required': ['action'], 'additionalProperties': False,
                  'properties': {'action': _enum(RECORDING_ACTIONS),
                                 'format': _enum(RECORDING_FORMATS),
                                 'name': {'type': 'string', 'pattern': _NAME.pattern}}},
    'drill': {'type': 'object', 'additionalProperties': False,
              'properties': {'enabled': {'type': 'boolean'},
                             'burr_speed_rpm': {'type': 'number', 'minimum': 0,
                                                'maximum': MAX_BURR_SPEED_RPM}}},
}
RESPONSE_SCHEMA = {'type': 'object', 'required': ['ok', 'message'],
                   'properties': {'ok': {'type': 'boolean'}, 'message': {'type': 'string'}}}

PARSERS = {
    'select_scene': parse_select_scene,
    'set_strategy': parse_set_strategy,
    'reset': parse_reset,
    'recording': parse_recording,
    'drill': parse_drill,
}


def response(message: str, **extra: Any) -> bytes:
    """A successful call's JSON answer."""
    return json.dumps({'ok': True, 'message': message, **extra}).encode()
