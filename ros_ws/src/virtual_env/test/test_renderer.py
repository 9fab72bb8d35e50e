"""ROS-free renderer: wall force, torque about the TCP, tooth sweep, passivity, bad input."""

import dataclasses
import math
from pathlib import Path
import subprocess
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from virtual_env.renderer import Renderer, RenderSettings, Tool
from virtual_env.scene import parse_scene, resolve_scene

HOME = np.array([0.0, 0.0, 0.20881468525362276])
WALL_Z = 0.19881468525362276
EYE = np.eye(3)
ZERO = np.zeros(3)
WALL_SCENE = resolve_scene('wall')


@pytest.fixture(scope='module')
def wall():
    return resolve_scene('wall')


@pytest.fixture(scope='module')
def tooth_renderer():
    return Renderer(resolve_scene('tooth'))


def approach(r, start, end, steps=200, rotation=EYE):
    w = None
    for s in np.linspace(0.0, 1.0, steps):
        w = r.render(start + s * (end - start), rotation, ZERO)
    return w


def test_renderer_is_ros_free():
    code = (
        'import sys, virtual_env.renderer, virtual_env.scene, virtual_env.tooth; '
        "assert 'rclpy' not in sys.modules, 'rclpy imported'"
    )
    subprocess.run([sys.executable, '-c', code], check=True, timeout=120)


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-0.05, 0.05),
    y=st.floats(-0.05, 0.05),
    depth=st.floats(0.0, 0.0019),
)
def test_wall_force_is_k_times_depth(x, y, depth):
    r = Renderer(WALL_SCENE)
    touch = np.array([x, y, WALL_Z + r.tool.burr_radius])
    approach(r, touch + [0, 0, 0.002], touch - [0, 0, depth], steps=20)
    w = r.render(touch - [0, 0, depth], EYE, ZERO)
    np.testing.assert_allclose(w[:3], [0.0, 0.0, 5.0e4 * depth], atol=0.01)


def test_wall_1mm_gives_50_newton_along_normal(wall):
    r = Renderer(wall)
    rb = r.tool.burr_radius
    surface_touch = np.array([0.0, 0.0, WALL_Z + rb])
    w = approach(r, HOME, surface_touch - [0, 0, 0.001])
    np.testing.assert_allclose(w[:3], [0.0, 0.0, 50.0], atol=0.02)
    np.testing.assert_allclose(w[3:], 0.0, atol=1e-9)
    assert r.penetration_depth == pytest.approx(0.001, abs=1e-6)
    np.testing.assert_allclose(r.proxy[2], WALL_Z + rb, atol=1e-6)
    # free above the wall: no force
    w = approach(r, r.proxy.copy() - [0, 0, 0.001], HOME, steps=50)
    np.testing.assert_array_equal(w, 0.0)


def test_wall_no_pop_through_on_large_jump(wall):
    r = Renderer(wall)
    r.render(HOME, EYE, ZERO)
    for _ in range(5):  # 20 mm below the wall at once; the proxy catches up in a few cycles
        w = r.render(HOME - [0, 0, 0.030], EYE, ZERO)
        assert r.proxy[2] >= WALL_Z + r.tool.burr_radius - 1e-6
    assert w[2] == pytest.approx(r.settings.max_force)


def test_sliding_on_wall_is_tangentially_free(wall):
    r = Renderer(wall)
    touch = np.array([0.0, 0.0, WALL_Z + r.tool.burr_radius])
    approach(r, HOME, touch - [0, 0, 0.0005])
    fz = []
    for x in np.linspace(0, 0.01, 100):
        w = r.render(touch + [x, 0, -0.0005], EYE, ZERO)
        fz.append(w[2])
        assert abs(w[0]) < 1e-6
    np.testing.assert_allclose(fz, 25.0, atol=0.01)


def test_off_centre_shaft_contact_torque_about_tcp():
    # a box whose +y face touches the side of the shaft 10 mm above the burr centre
    h = 0.010
    depth = 0.0002
    tool = Tool()
    scene = parse_scene(
        {
            'objects': [
                {
                    'name': 'post',
                    'type': 'box',
                    'size': [0.01, 0.01, 0.002],
                    'pose': {'position': [0.0, -0.005 - tool.shaft_radius + depth, h]},
                    'stiffness': 1.0e4,
                    'damping': 0.0,
                }
            ]
        },
        'test',
        Path('.'),
    )
    r = Renderer(scene, tool)
    x = np.zeros(3)
    r.render(np.array([0.0, 2.0 * depth, 0.0]), EYE, ZERO)  # free first (a shaft inside: released)
    w = r.render(x, EYE, ZERO)
    assert r.n_contacts >= 1
    f = w[:3]
    assert f[1] == pytest.approx(1.0e4 * depth, rel=1e-3)
    assert abs(f[0]) < 1e-3 * f[1] and abs(f[2]) < 1e-3 * f[1]
    # torque = lever (contact point - TCP) x force; the box spans z = h +- 1 mm
    lever_z = np.array([r.contact_points[i][2] for i in range(r.n_contacts)])
    assert np.all(np.abs(lever_z - h) <= 0.001 + 1e-9)
    expected = np.cross(r.contact_points[0] - x, f)
    np.testing.assert_allclose(w[3:], expected, atol=1e-9)
    assert w[3] == pytest.approx(-h * f[1], rel=0.11)  # tau_x = -z f_y about the TCP


def test_shaft_torque_tilted_tool_on_wall(wall):
    # tool tilted 95 deg (shaft pointing slightly down): the shaft end digs into the wall away
    # from the TCP, which gives a torque about the TCP
    r = Renderer(wall, settings=RenderSettings(max_torque=100.0, max_force=1e3))
    a = math.radians(95.0)
    R = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    x = np.array([0.0, 0.0, WALL_Z + r.tool.burr_radius + 0.003])
    w = approach(r, x, x - [0, 0, 0.0035], rotation=R)
    assert r.n_contacts >= 2 and r.contact_objects[0] == 0
    assert w[2] > 25.0
    assert abs(w[3]) > 1e-3
    # torque = sum over shaft contacts of (contact point - TCP) x (k depth n); burr: no torque
    x = x - [0, 0, 0.0035]
    torque = sum(
        np.cross(r.contact_points[i] - x, r.contact_depths[i] * 5.0e4 * r.contact_normals[i])
        for i in range(1, r.n_contacts)
    )
    np.testing.assert_allclose(w[3:], torque, rtol=1e-6, atol=1e-9)


def test_tooth_sweep_continuous_no_pop_through(tooth_renderer):
    r = tooth_renderer
    r.reset()
    # descend 0.6 mm into the occlusal surface, then sweep mesio-distally across the crown
    y = 0.0025
    start = np.array([-0.008, y, HOME[2] - 0.0025])
    r.render(start + [0, 0, 0.004], EYE, ZERO)
    forces = []
    prev = None
    xs = np.linspace(-0.008, 0.008, 4001)  # 4 um per cycle (4 mm/s at 1 kHz)
    for x in xs:
        goal = np.array([x, y, start[2]])
        w = r.render(goal, EYE, ZERO)
        f = w[:3].copy()
        forces.append(f)
        clr, _, _ = r.clearance(r.proxy)
        assert clr >= -1e-6  # proxy never inside
        assert r.proxy[2] >= goal[2] - 1e-9 or np.linalg.norm(f) == 0.0
        if prev is not None:
            assert np.linalg.norm(f - prev) < 1.5, f'jump at x={x}: {prev} -> {f}'
        prev = f
    forces = np.array(forces)
    assert np.max(forces[:, 2]) > 10.0  # the sweep did hit the crown
    assert np.all(np.isfinite(forces))


def test_tooth_descent_never_pops_through_cusp(tooth_renderer):
    r = tooth_renderer
    r.reset()
    top = np.array([0.0022, 0.0022, HOME[2]])
    prev_z = None
    for z in np.linspace(0.0, -0.02, 400):  # 20 mm down, through the whole crown
        w = r.render(top + [0, 0, z], EYE, ZERO)
        assert r.clearance(r.proxy)[0] >= -1e-6
        if prev_z is not None:
            assert r.proxy[2] >= prev_z - 0.0006  # proxy never dives through
        prev_z = r.proxy[2]
    # pushed 20 mm down, the proxy slid off the cusp and round the side of the crown
    # (the locally closest free point), it did not pass through it
    assert np.hypot(r.proxy[0], r.proxy[1]) > 0.0044 + r.tool.burr_radius - 1e-4
    assert np.linalg.norm(w[:3]) == pytest.approx(r.settings.max_force, rel=1e-3)


def bounce(scene, passivity, damping, v0=-0.3, mass=0.3):
    """Drop a free mass on the wall; 1 kHz sampling, zero-order hold, fine plant integration.
    Returns the rebound speed (m/s) after the first contact."""
    obj = dataclasses.replace(scene.objects[0], damping=damping)
    r = Renderer(
        dataclasses.replace(scene, objects=(obj,)),
        settings=RenderSettings(passivity=passivity, max_force=1e3),
    )
    T, sub = 1e-3, 20
    z = WALL_Z + r.tool.burr_radius + 0.0005
    v = v0
    was_in = False
    for _ in range(200):
        f = r.render(np.array([0.0, 0.0, z]), EYE, np.array([0.0, 0.0, v]), T)[2]
        for _ in range(sub):  # continuous plant between the samples
            v += f / mass * T / sub
            z += v * T / sub
        if was_in and not r.in_contact:
            return v
        was_in = r.in_contact
    raise AssertionError('no rebound')


@pytest.mark.parametrize('v0', [-0.05, -0.3, -1.0])
def test_passivity_bouncing_mass_does_not_gain_energy(wall, v0):
    # the paper's 50 N/mm wall: a pure spring at 1 kHz returns more energy than it took ...
    assert bounce(wall, passivity=False, damping=0.0, v0=v0) > 1.05 * abs(v0)
    # ... the passivity controller removes it (up to 0.3 m/s without any scene damping: at
    # 1 m/s the unilateral clamp leaves ~2 % over) ...
    if abs(v0) <= 0.3:
        assert bounce(wall, passivity=True, damping=0.0, v0=v0) <= abs(v0)
    # ... and so does the scene damping (>= k T / 2), with or without the controller
    assert bounce(wall, passivity=False, damping=wall.objects[0].damping, v0=v0) <= abs(v0)
    assert bounce(wall, passivity=True, damping=wall.objects[0].damping, v0=v0) <= abs(v0)


def test_non_finite_input_is_rejected(wall):
    r = Renderer(wall)
    assert r.render(np.array([np.nan, 0, 0]), EYE, ZERO) is None
    assert r.render(HOME, np.full((3, 3), np.inf), ZERO) is None
    assert r.render(HOME, EYE, np.array([0, np.inf, 0])) is None
    w = r.render(HOME, EYE, ZERO)
    assert np.all(np.isfinite(w))


def test_bad_tool_rejected():
    with pytest.raises(ValueError):
        Tool(burr_radius=0.001, shaft_radius=0.002)
    with pytest.raises(ValueError):
        Tool(burr_radius=float('nan'))


def _push_out_after_an_unobserved_sink(scene, applied: bool) -> list[float]:
    """The tool rests 0.1 mm in the wall; the controller dies (no poses) and the tool sinks
    1 mm deeper meanwhile; poses come back and the tool is pushed out at 5 mm/s, with 3 mm/s
    of lateral velocity noise. While ``not applied`` the renderer is told that the device does
    not apply its output (the driver ramps back in), until 100 ms into the push. Returns the
    passivity damping of each cycle of the push [N s/m]."""
    r = Renderer(scene)
    rng = np.random.default_rng(3)
    x = np.array([0.0, 0.0, WALL_Z + r.tool.burr_radius - 1e-4])
    for _ in range(200):
        r.render(x, EYE, np.zeros(3), 1e-3)
    assert r.in_contact and r.passivity_damping == 0.0
    r.set_output_applied(applied)
    x = x - np.array([0.0, 0.0, 1e-3])
    damping = []
    for k in range(300):
        if k == 100:
            r.set_output_applied(True)  # engaged again
        x = x + np.array([0.0, 0.0, 5e-6])
        v = np.array([rng.normal(0.0, 3e-3), rng.normal(0.0, 3e-3), 5e-3])
        r.render(x, EYE, v, 1e-3)
        damping.append(r.passivity_damping)
    return damping


def test_the_passivity_observer_is_credited_while_the_output_is_not_applied(wall):
    # the old behaviour: the sink was not observed, so pushing the tool back out reads as
    # energy the wall generated, and the controller damps the (noisy) motion at its cap
    told_nothing = _push_out_after_an_unobserved_sink(wall, applied=True)
    assert max(told_nothing) == pytest.approx(300.0)
    # told (the driver not engaged): credited with what the spring holds, no damping while
    # unobserved, nor after, when the observer goes on from that credit
    told = _push_out_after_an_unobserved_sink(wall, applied=False)
    assert max(told[:100]) == 0.0
    assert max(told) < 1.0, max(told)


def test_output_applied_survives_a_reset_and_a_hand_over(wall):
    r = Renderer(wall)
    assert r.output_applied
    r.set_output_applied(False)
    r.reset(keep_output=True)
    assert not r.output_applied
    new = Renderer(wall)
    new.hand_over_from(r)
    assert not new.output_applied
