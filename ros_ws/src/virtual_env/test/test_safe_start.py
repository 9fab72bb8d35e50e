"""Renderer safe start (issue 13): a tool found inside an object at a start, a reset or a scene
change is either re-acquired on the surface with its force slewed in, or released (zero force
until it has left every object); never a force pulling into an object, no step > 1 N a cycle.

"Into the object" is checked against a reference geometry independent of the renderer's
kernels: the wall's plane, and for the molar the nearest point of its triangles (trimesh) with
the inside/outside sign from the generalised winding number (numpy). The outward normal ``n``
at the TCP is the direction from the nearest surface point to the TCP (reversed inside); a
force pulls into the object when ``F . n < 0``.
"""

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.spatial import cKDTree
import trimesh

from virtual_env import renderer as rmod
from virtual_env._render_kernels import ENGAGE_MAX_DT_S
from virtual_env.renderer import Renderer, RenderSettings
from virtual_env.scene import Mesh, parse_scene, resolve_scene

HOME = np.array([0.0, 0.0, 0.20881468525362276])
WALL_Z = 0.19881468525362276
R = 0.001  # m, default burr radius
DT = 0.001
EYE = np.eye(3)
ZERO = np.zeros(3)
MAX_STEP_N = 1.0
RATE = RenderSettings().engage_force_rate  # N/s
FIXTURES = [HealthCheck.function_scoped_fixture]  # module renderers, reset per example


class MolarReference:
    """Signed distance and outward normal of the molar, independent of the renderer."""

    def __init__(self, mesh: Mesh):
        self.tris = mesh.vertices[mesh.faces]
        self.centroids = cKDTree(self.tris.mean(axis=1))
        self.forget()

    def forget(self):
        self._last = None  # (x, signed distance) of the last query: the side is kept while
        # the TCP moves less than its distance from the surface (no crossing possible)

    def winding(self, x):
        a, b, c = (self.tris[:, i] - x for i in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
        det = np.einsum('ij,ij->i', a, np.cross(b, c))
        div = (la * lb * lc + np.einsum('ij,ij->i', a, b) * lc
               + np.einsum('ij,ij->i', a, c) * lb + np.einsum('ij,ij->i', b, c) * la)
        return np.arctan2(det, div).sum() / (2.0 * np.pi)

    def signed(self, x):
        """(signed distance of x to the surface, outward unit normal at x)."""
        _, idx = self.centroids.query(x, k=64)
        cand = self.tris[idx]
        q = trimesh.triangles.closest_point(cand, np.tile(x, (len(cand), 1)))
        dist = np.linalg.norm(q - x, axis=1)
        i = int(np.argmin(dist))
        d = float(dist[i])
        n = (x - q[i]) / max(d, 1e-15)
        last = self._last
        if last is not None and np.linalg.norm(x - last[0]) < abs(last[1]):
            inside = last[1] < 0.0
        else:
            inside = self.winding(x) > 0.5
        self._last = (x.copy(), -d if inside else d)
        return (-d, -n) if inside else (d, n)


def wall_reference(x):
    return float(x[2] - WALL_Z), np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope='module')
def wall_renderer():
    return Renderer(resolve_scene('wall'))


@pytest.fixture(scope='module')
def molar_renderer():
    """The molar alone (no jaw block): the reference is then one closed surface."""
    scene = resolve_scene('tooth')
    molar = scene.objects[0]
    return Renderer(scene.__class__(name='molar', objects=(molar,), source=scene.source))


@pytest.fixture(scope='module')
def molar_reference(molar_renderer):
    return MolarReference(molar_renderer.scene.objects[0])


def fresh(r: Renderer) -> Renderer:
    """A renderer as after a process start (no proxy, no previous output)."""
    r.reset()
    r.start_events.clear()
    r.start_reason = ''
    return r


def frame_z_to(n):
    """A rotation whose z axis (the shaft) is ``n``."""
    z = np.asarray(n, float) / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def run_path(r, path, rot, reference, eps=1e-9, clamp_ok=False):
    """Render ``path`` (N, 3); check every cycle (``clamp_ok``: the path holds the tool so
    deep that the physics asks for more than max_force). Returns (forces (N, 3), states,
    the largest force into the object [N], largest step [N])."""
    forces = np.zeros((len(path), 3))
    states = []
    worst_into = 0.0
    v_prev = path[0]
    for k, x in enumerate(path):
        v = (x - v_prev) / DT
        v_prev = x
        w = r.render(x, rot, v, DT)
        assert w is not None and np.all(np.isfinite(w))
        f = w[:3].copy()
        forces[k] = f
        states.append(r.start_state)
        if r.start_state in (rmod.RELEASED, rmod.WAITING):
            assert not np.any(w), (k, r.start_reason, w)  # released: no force at all
        fm = float(np.linalg.norm(f))
        assert clamp_ok or fm < r.settings.max_force - 1e-6, (k, fm)  # never at the clamp
        if fm > eps:
            d, n = reference(x)
            if d < R:  # the burr touches or is inside: F . n >= 0
                worst_into = max(worst_into, -float(f @ n))
        if k and states[-2] == rmod.RELEASED and states[-1] != rmod.RELEASED:
            d, _ = reference(x)
            assert d >= R - 1e-6, (k, d)  # left the release only once the burr is free
    steps = np.linalg.norm(np.diff(forces, axis=0), axis=1)
    return forces, states, worst_into, float(steps.max(initial=0.0))


def approach(r, start, end, cycles=400):
    """From free space at ``start`` to ``end`` (normal rendering, no safe start)."""
    w = None
    for s in np.linspace(0.0, 1.0, cycles):
        w = r.render(start + s * (end - start), EYE, ZERO)
    return w


def in_out_path(x0, n, direction, amplitude, speed, cycles, leave):
    """From ``x0``: out and back in along ``direction`` (turned to the outward side of the
    normal ``n``) as a triangle wave of ``amplitude`` at ``speed``, then (``leave``) straight
    out along ``n``."""
    u = direction / np.linalg.norm(direction)
    if u @ n < 0.0:
        u = -u
    s = np.cumsum(np.full(cycles, speed * DT))
    phase = (s / max(amplitude, 1e-9)) % 2.0
    a = amplitude * np.where(phase < 1.0, phase, 2.0 - phase)
    path = x0 + a[:, None] * u
    if leave:  # 6 mm out at 10 mm/s
        out = np.arange(1, 600)[:, None] * (0.01 * DT) * n
        path = np.vstack([path, path[-1] + out])
    return smooth(path)


def smooth(path, window=41):
    """A hand's path: the corners rounded (moving average, twice) so that the velocity has no
    jumps (a velocity step is an infinite acceleration, and steps the damping force)."""
    kernel = np.ones(window) / window
    for _ in range(2):
        padded = np.vstack([np.repeat(path[:1], window, 0), path, np.repeat(path[-1:], window, 0)])
        path = np.column_stack([np.convolve(padded[:, i], kernel, 'same') for i in range(3)])
        path = path[window:-window]
    return path


# ---------------------------------------------------------------------------- the wall
@pytest.mark.parametrize('depth', [0.0001, 0.0005, 0.0015, 0.003])
def test_restart_in_contact_on_the_wall_keeps_the_wall(wall_renderer, depth):
    """A restart with the burr ``depth`` into the wall: the proxy is re-found on the surface
    and the force slews in at engage_force_rate to the wall's k * depth, straight up."""
    r = fresh(wall_renderer)
    x = np.array([0.0, 0.0, WALL_Z + R - depth])
    k = r.scene.objects[0].stiffness
    full = min(k * depth, r.settings.max_force)  # 3 mm held rigidly: the clamp, ramped
    n_ramp = int(np.ceil(full / (RATE * DT)))
    forces, states, into, step = run_path(r, np.tile(x, (n_ramp + 50, 1)), EYE, wall_reference,
                                          clamp_ok=True)
    assert r.start_events == {rmod.REACQUIRED: 1}
    assert states[0] == rmod.ENGAGING and states[-1] == rmod.TRACKING
    np.testing.assert_allclose(r.proxy, [0.0, 0.0, WALL_Z + R], atol=1e-9)
    assert into == 0.0 and step <= RATE * DT + 1e-9
    np.testing.assert_allclose(forces[:, :2], 0.0, atol=1e-9)
    # full force after full / rate (within one cycle), and kept
    assert forces[n_ramp - 2, 2] < full
    np.testing.assert_allclose(forces[n_ramp:, 2], full, rtol=1e-6)


def test_a_stalled_renderer_resumes_its_ramp_where_it_was(wall_renderer):
    """A renderer that stalls while ramping in (its next pose arrives 0.7 s later: a loaded
    machine, a start-up) goes on from its last output by at most the rate times
    ENGAGE_MAX_DT_S, not by the rate times the stall (35 N at once: a jolt at the hand)."""
    r = fresh(wall_renderer)
    x = np.array([0.0, 0.0, WALL_Z + R - 0.002])
    for _ in range(20):
        before = float(r.render(x, EYE, ZERO, DT)[2])
    assert r.start_state == rmod.ENGAGING and 0.0 < before < 2.0
    after = float(r.render(x, EYE, ZERO, 0.7)[2])
    assert after - before == pytest.approx(RATE * ENGAGE_MAX_DT_S, rel=1e-6)
    assert after - before <= MAX_STEP_N


@settings(max_examples=12, deadline=None, suppress_health_check=FIXTURES)
@given(
    depth=st.floats(0.0, 0.003),
    tilt=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    direction=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
    amplitude=st.floats(0.0, 0.003),
    speed=st.floats(0.001, 0.01),
)
def test_wall_random_starts_never_pull_in(wall_renderer, depth, tilt, direction, amplitude,
                                          speed):
    r = fresh(wall_renderer)
    x0 = np.array([0.0, 0.0, WALL_Z + R - depth])
    d = np.array(direction) + np.array([0.0, 0.0, 1e-3])
    path = in_out_path(x0, np.array([0.0, 0.0, 1.0]), d, amplitude, speed, 400, leave=True)
    _, states, into, step = run_path(r, path, frame_z_to([tilt[0], tilt[1], 1.0]),
                                     wall_reference)
    assert into <= 1e-9
    assert step <= MAX_STEP_N
    assert states[-1] == rmod.TRACKING


# ---------------------------------------------------------------------------- the molar
def molar_start(reference: MolarReference, index: int, depth: float):
    """A start pose: burr ``depth`` into the molar at one of its upper triangles, the shaft
    along that triangle's outward normal."""
    upper = np.flatnonzero(reference.tris[:, :, 2].mean(axis=1)
                           > reference.tris[:, :, 2].min() + 0.002)
    t = reference.tris[upper[index % len(upper)]]
    q = t.mean(axis=0)
    n = np.cross(t[1] - t[0], t[2] - t[0])
    n /= np.linalg.norm(n)
    return q + (R - depth) * n, n


@settings(max_examples=12, deadline=None, suppress_health_check=FIXTURES)
@given(
    index=st.integers(0, 100_000),
    depth=st.floats(0.0, 0.004),  # burr penetration: TCP from 1 mm above to 3 mm inside
    direction=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
    amplitude=st.floats(0.0, 0.003),
    speed=st.floats(0.001, 0.01),
)
def test_molar_random_starts_never_pull_in_nor_step(molar_renderer, molar_reference, index,
                                                    depth, direction, amplitude, speed):
    r = fresh(molar_renderer)
    molar_reference.forget()
    x0, n = molar_start(molar_reference, index, depth)
    path = in_out_path(x0, n, np.array(direction) + 1e-3 * n, amplitude, speed, 300,
                       leave=True)
    # the depth where the path starts (the hand's smoothed path can begin a little off x0,
    # and the nearest facet need not be the chosen one): what the renderer judges
    start_depth = R - molar_reference.signed(path[0])[0]
    _, states, into, step = run_path(r, path, frame_z_to(n), molar_reference.signed)
    assert into <= 1e-6, into
    assert step <= MAX_STEP_N, step
    # deeper than reacquire_max_depth (or the centre inside): released until it has left
    if start_depth > r.settings.reacquire_max_depth + 1e-5:
        assert states[0] == rmod.RELEASED, (start_depth, r.start_reason)
    assert states[-1] == rmod.TRACKING  # once out, it renders again


def test_deep_in_the_molar_is_released_not_trapped(molar_renderer, molar_reference):
    """The reported trap: 1.5-3 mm inside, the old renderer stepped 0 -> 41 N and pulled the
    tool in at the clamp. Released: zero force until out, then free rendering."""
    for depth in (0.0025, 0.003, 0.004):
        r = fresh(molar_renderer)
        molar_reference.forget()
        x0, n = molar_start(molar_reference, 7, depth)
        out = x0 + np.arange(0, 800)[:, None] * 1e-5 * n  # 10 mm/s straight out
        forces, states, into, _ = run_path(r, out, frame_z_to(n), molar_reference.signed)
        assert r.start_events.get(rmod.CENTRE_INSIDE) == 1
        left = states.index(rmod.TRACKING)
        assert not np.any(forces[:left])
        assert molar_reference.signed(out[left])[0] >= R - 1e-6
        assert into == 0.0 and states[-1] == rmod.TRACKING


def test_shallow_on_the_molar_is_reacquired(molar_renderer, molar_reference):
    r = fresh(molar_renderer)
    molar_reference.forget()
    x0, n = molar_start(molar_reference, 11, 0.0003)
    forces, states, into, step = run_path(r, np.tile(x0, (400, 1)), frame_z_to(n),
                                          molar_reference.signed)
    assert r.start_events == {rmod.REACQUIRED: 1}
    assert states[-1] == rmod.TRACKING and into <= 1e-6 and step <= RATE * DT + 1e-6
    k = r.scene.objects[0].stiffness
    assert float(forces[-1] @ n) == pytest.approx(k * 0.0003, rel=0.1)


# ---------------------------------------------------------------------------- scene changes
def test_scene_switch_wall_to_tooth_with_the_tool_where_the_tooth_is(wall_renderer):
    """Pushing 10 N on the wall, the scene becomes the tooth: the old force fades at the
    engage rate (no step), the tool is inside the jaw/molar and released, the output goes to
    zero and stays there until it has left."""
    old = fresh(wall_renderer)
    x = np.array([0.0, 0.0, WALL_Z + R - 0.0002])
    for _ in range(400):
        w = old.render(x, EYE, ZERO)
    assert w[2] == pytest.approx(10.0)
    assert old.start_events == {rmod.REACQUIRED: 1}
    new = Renderer(resolve_scene('tooth'))
    new.hand_over_from(old)
    forces = [w[:3].copy()]
    for _ in range(400):
        forces.append(new.render(x, EYE, ZERO)[:3].copy())
    forces = np.array(forces)
    assert new.start_state == rmod.RELEASED
    assert np.linalg.norm(np.diff(forces, axis=0), axis=1).max() <= RATE * DT + 1e-9
    n_fade = int(np.ceil(10.0 / (RATE * DT)))
    assert np.all(forces[:, :2] == 0.0) and np.all(forces[:, 2] >= 0.0)  # up, out of the jaw
    np.testing.assert_array_equal(forces[n_fade + 1:], 0.0)
    assert new.start_events[rmod.HANDED_OVER] == 1


def test_scene_switch_to_the_wall_while_pushing_reacquires(molar_renderer):
    """Tool or scene change on the wall itself (a new renderer on the same wall): the contact
    is re-acquired; the old force fades while the new one ramps in, and never drops."""
    scene = resolve_scene('wall')
    old = Renderer(scene)
    x = np.array([0.0, 0.0, WALL_Z + R - 0.0002])
    approach(old, x + [0.0, 0.0, 0.001], x)
    new = Renderer(scene, rmod.Tool(burr_radius=0.0012, shaft_radius=0.0005))
    new.hand_over_from(old)
    forces = np.array([new.render(x, EYE, ZERO)[2] for _ in range(400)])
    assert new.start_events == {rmod.HANDED_OVER: 1, rmod.REACQUIRED: 1}
    assert np.abs(np.diff(np.r_[10.0, forces])).max() <= 2.0 * RATE * DT + 1e-9
    assert forces.min() >= 10.0 - 1e-9  # the wall is never lost
    assert forces[-1] == pytest.approx(scene.objects[0].stiffness * 0.0004)


# ---------------------------------------------------------------------------- voxel tooth
def test_voxel_tooth_start_inside_and_shallow(tmp_path):
    from virtual_env.tissue import DENTINE, make_volume, save_volume_file
    h = 1e-4
    labels = np.full((40, 40, 12), DENTINE, np.uint8)
    origin = [-39 * h / 2, -39 * h / 2, -11 * h]
    path = tmp_path / 'block.npz'
    save_volume_file(path, make_volume(labels, h, origin, 'block'))
    r = Renderer(parse_scene({'objects': [{'name': 'block', 'type': 'volume',
                                          'file': str(path)}]}, 'test', tmp_path))
    top = 0.5 * h  # the voxels are balls around their centres, the top layer's at z = 0

    def ref(x):
        return float(x[2] - top), np.array([0.0, 0.0, 1.0])

    # shallow: re-acquired, pushes up
    x = np.array([0.0, 0.0, top + R - 0.0002])
    forces, states, into, step = run_path(r, np.tile(x, (300, 1)), EYE, ref)
    assert r.start_events == {rmod.REACQUIRED: 1} and into == 0.0
    assert forces[-1, 2] > 1.0 and step <= RATE * DT + 1e-9
    # the centre inside the voxels: released until out
    r = fresh(r)
    out = np.array([0.0, 0.0, -0.0005]) + np.arange(400)[:, None] * np.array([0, 0, 1e-5])
    forces, states, into, _ = run_path(r, out, EYE, ref)
    assert states[0] == rmod.RELEASED and states[-1] == rmod.TRACKING
    assert r.start_events.get(rmod.CENTRE_INSIDE) == 1 and into == 0.0


def test_shaft_inside_an_object_releases():
    """The burr free but its shaft through a box: released (FCL's normal there is no way out)."""
    box = {'name': 'b', 'type': 'box', 'size': [0.004, 0.004, 0.004], 'stiffness': 1e4,
           'damping': 5.0, 'pose': {'position': [0.0, 0.0, 0.008]}}
    scene = parse_scene({'objects': [box]}, 'test', None)
    r = Renderer(scene)
    w = r.render(np.zeros(3), EYE, ZERO)
    assert r.start_state == rmod.RELEASED and r.start_reason == rmod.SHAFT_INSIDE
    assert not np.any(w)
    r.render(np.array([0.01, 0.0, 0.0]), EYE, ZERO)
    assert r.start_state == rmod.TRACKING


def test_inside_mesh_agrees_with_the_winding_number(molar_renderer, molar_reference):
    """The kernel's ray-parity vote against the generalised winding number (numpy)."""
    rng = np.random.default_rng(3)
    tris = molar_reference.tris.reshape(-1, 3)
    lo, hi = tris.min(axis=0) - 5e-4, tris.max(axis=0) + 5e-4
    points = rng.uniform(lo, hi, (300, 3))
    ours = np.array([molar_renderer._inside_mesh(p) >= 0 for p in points])
    reference = np.array([molar_reference.winding(p) > 0.5 for p in points])
    assert 50 < ours.sum() < 250  # both sides sampled
    np.testing.assert_array_equal(ours, reference)
