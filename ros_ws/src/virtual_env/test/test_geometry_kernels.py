"""Numba geometry kernels: plane projection, feature distances, the multi-contact proxy."""

import itertools

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.optimize import linprog, minimize

from virtual_env import _geometry_kernels as geometry
from virtual_env.renderer import Renderer
from virtual_env.scene import resolve_scene

HOME = np.array([0.0, 0.0, 0.20881468525362276])
EYE = np.eye(3)
ZERO = np.zeros(3)


@pytest.fixture(scope='module')
def tooth():
    return Renderer(resolve_scene('tooth'))


def press(r, xy, force=25.0):
    """Lower the tool at ``xy`` until the contact force reaches ``force``; return the TCP."""
    r.reset()
    goal = HOME.copy()
    goal[:2] = xy
    for _ in range(20000):
        if r.render(goal, EYE, ZERO)[2] >= force:
            return goal
        goal[2] -= 2e-6
    raise AssertionError('no contact')


unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=60, deadline=None)
@example(  # nearly dependent planes whose feasible set starts 5e5 m away: skipped
    normals=[(0.0, 0.0, -1.0), (0.25, 5.960464477539063e-08, 0.4296875), (0.0, 0.0, 1.0),
             (-1.0, 0.0, 0.0)],
    offsets=[0.0, 0.0, -1.0, 0.125, 0.0, 0.0], x=(0.0, 0.0, 0.0))
@given(
    normals=st.lists(unit, min_size=1, max_size=geometry.MAX_PLANES),
    offsets=st.lists(st.floats(-1.0, 1.0), min_size=geometry.MAX_PLANES),
    x=st.tuples(*[st.floats(-2.0, 2.0)] * 3),
)
def test_project_on_planes_is_the_qp_optimum(normals, offsets, x):
    k = len(normals)
    planes = np.zeros((geometry.MAX_PLANES, 4))
    n = np.array(normals) / np.linalg.norm(normals, axis=1, keepdims=True)
    planes[:k, :3] = n
    planes[:k, 3] = offsets[:k]
    x = np.array(x)
    q0, q1, q2, mask = geometry._project_on_planes(x[0], x[1], x[2], planes, k)
    ref = minimize(
        lambda q: np.sum((q - x) ** 2),
        x,
        jac=lambda q: 2.0 * (q - x),
        constraints=[{'type': 'ineq', 'fun': lambda q: n @ q - planes[:k, 3]}],
        method='SLSQP',
        options={'ftol': 1e-14, 'maxiter': 500},
    )
    if mask < 0:
        # only infeasible or degenerate sets are skipped: degenerate, two or three of the
        # planes nearly dependent (the Gram determinant the kernel divides by below 1e-9);
        # their feasible set may start arbitrarily far away (one case: 5e5 m off along a
        # 1e-7 component), so SLSQP finding a point there says nothing.
        feasible = linprog(np.zeros(3), A_ub=-n, b_ub=-planes[:k, 3],
                           bounds=[(None, None)] * 3).status == 0
        grams = [np.linalg.det(n[list(ix)] @ n[list(ix)].T) for size in (2, 3)
                 for ix in itertools.combinations(range(k), size)]
        assert not feasible or (grams and min(grams) < 1e-8), grams
        return
    q = np.array([q0, q1, q2])
    # rounding grows with the length of the step (near-parallel planes need long ones)
    tol = 1e-9 * (1.0 + np.linalg.norm(q - x))
    assert np.all(n @ q >= planes[:k, 3] - tol)  # feasible
    if ref.success and np.all(n @ ref.x >= planes[:k, 3] - tol):
        assert np.sum((q - x) ** 2) <= np.sum((ref.x - x) ** 2) * (1.0 + 1e-6) + 1e-7
    # the reported active planes hold with equality
    for i in range(k):
        if mask & (1 << i):
            assert n[i] @ q == pytest.approx(planes[i, 3], abs=tol)


def test_feature_distance_matches_nearest(tooth):
    rng = np.random.default_rng(3)
    centre = np.array([0.0, 0.0, 0.2018528])
    geo = tooth._geo
    hs, sp, bx, tris, fnorm = geo[:5]
    checked = 0
    for p in centre + rng.uniform(-0.007, 0.007, size=(300, 3)):
        d, nx, ny, nz, obj, kind, idx = geometry.nearest(*p, *geo)
        if kind < 0:
            continue
        fd, fx, fy, fz = geometry.feature_distance(*p, kind, idx, hs, sp, bx, tris, fnorm)
        assert fd == pytest.approx(d, abs=1e-12)
        np.testing.assert_allclose([fx, fy, fz], [nx, ny, nz], atol=1e-9)
        checked += 1
    assert checked > 200


def test_fossa_proxy_is_the_locally_nearest_free_point(tooth):
    """In the central fossa the burr rests on several facets at once: the proxy must be the
    free point nearest the TCP (no free point close by is nearer), found without iterating."""
    goal = press(tooth, np.array([0.0, 0.0]))
    for _ in range(20):  # settle
        tooth.render(goal, EYE, ZERO)
    p = tooth.proxy.copy()
    assert tooth._out[8] == 0  # direct (multi-plane) solution, no fallback iterations
    assert abs(tooth._out[7]) <= 2 * tooth.settings.tolerance  # touching
    touched = tooth._features[tooth._features[:, 0] >= 0]
    assert len(touched) >= 2  # a concave corner: more than one facet carries the burr
    r = tooth.tool.burr_radius
    dist = np.linalg.norm(p - goal)
    rng = np.random.default_rng(0)
    for q in p + rng.normal(size=(400, 3)) * 2e-6:
        clearance, _, _ = tooth.clearance(q)
        if clearance >= 0.0:
            assert np.linalg.norm(q - goal) >= dist - 1e-9, 'a free point nearer the TCP'
    assert dist > 0.3e-3 and tooth.clearance(p)[0] >= -tooth.settings.tolerance
    assert r == tooth.tool.burr_radius


@pytest.mark.parametrize('speed', [0.004, 0.05, 0.2])
def test_fast_slide_over_cusps_keeps_contact(tooth, speed):
    """Pressed 0.4 mm into the crown and swept over cusp tips and the fossa at up to 0.2 m/s:
    the burr stays in contact every cycle (warm-started planes never leave it hovering)."""
    tooth.reset()
    y = 0.0018
    xs = np.arange(-0.0035, 0.0035, speed * 1e-3)
    z0 = HOME[2] - 0.003
    tooth.render(np.array([xs[0], y, z0 + 0.003]), EYE, ZERO)
    # descend at the start of the sweep
    for z in np.linspace(z0 + 0.003, z0, 300):
        tooth.render(np.array([xs[0], y, z]), EYE, ZERO)
    lost = 0
    for x in xs:
        w = tooth.render(np.array([x, y, z0]), EYE, ZERO)
        clearance, _, _ = tooth.clearance(tooth.proxy)
        assert clearance >= -1e-6
        if not tooth.in_contact or np.linalg.norm(w[:3]) < 5.0:
            lost += 1
    assert lost == 0


def test_lift_off_clears_the_features(tooth):
    goal = press(tooth, np.array([0.0, 0.0]))
    assert np.any(tooth._features[:, 0] >= 0)
    tooth.render(goal + [0, 0, 0.0004], EYE, ZERO)  # lift: below s_max in one cycle
    tooth.render(goal + [0, 0, 0.0008], EYE, ZERO)
    w = tooth.render(goal + [0, 0, 0.003], EYE, ZERO)
    np.testing.assert_array_equal(w, 0.0)
    assert not tooth.in_contact
    assert np.all(tooth._features[:, 0] < 0)
