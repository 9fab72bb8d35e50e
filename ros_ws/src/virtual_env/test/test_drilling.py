"""Drilling on the voxel tooth: removal only with the drill on, the removal model's
dependence on force, speed and tissue, no pop-through of a thin wall, force continuity,
reset bit for bit, save/load, bad parameters, events, the scripted sessions."""

from pathlib import Path

import numpy as np
import pytest

from virtual_env.drilling import (
    RPM,
    CuttingModel,
    parse_removal_cloud,
    removal_cloud_data,
    removal_rate,
)
from virtual_env.renderer import Renderer
from virtual_env.scene import parse_scene
from virtual_env.tissue import (
    CARIES,
    DENTINE,
    ENAMEL,
    PULP,
    VolumeError,
    make_volume,
    save_volume_file,
)

EYE = np.eye(3)
ZERO = np.zeros(3)
H = 1e-4  # m, voxel edge
R = 0.001  # m, burr radius


def block_scene(tmp_path: Path, labels: np.ndarray, name='block', extra=()):
    """A scene with one voxel volume whose top layer is at z = 0 (voxel centres), x/y centred."""
    nx, ny, nz = labels.shape
    origin = [-(nx - 1) * H / 2, -(ny - 1) * H / 2, -(nz - 1) * H]
    path = tmp_path / f'{name}.npz'
    save_volume_file(path, make_volume(labels, H, origin, name))
    objs = [{'name': name, 'type': 'volume', 'file': str(path)}, *extra]
    return parse_scene({'objects': objs}, 'test', tmp_path)


def slab(label, nz=12, n=50):
    lab = np.zeros((n, n, nz), np.uint8)
    lab[...] = label
    return lab


@pytest.fixture(scope='module')
def dentine(tmp_path_factory):
    return block_scene(tmp_path_factory.mktemp('d'), slab(DENTINE), 'dentine')


def touch(r, xy=(0.0, 0.0)):
    """Lower the burr onto the block's top until it touches; return the TCP."""
    x = np.array([xy[0], xy[1], R + H / 2 + 0.001])
    r.reset()
    for _ in range(4000):  # down to 3 mm below the top (into a hole drilled before)
        r.render(x, EYE, ZERO)
        if r.in_contact:
            return x
        x[2] -= 1e-6
    raise AssertionError('no contact')


def press(r, force, seconds, xy=(0.0, 0.0), direction=(0.0, 0.0, -1.0)):
    """A hand that pushes the burr with a constant force: the TCP is held force/k beyond the
    proxy. Returns the removed voxels per cycle."""
    touch(r, xy)
    d = np.asarray(direction, float)
    removed = []
    total = 0
    for _ in range(int(seconds * 1000)):
        k = r.tooth.dstate[1] if r.tooth.dstate[1] > 0 else r.tooth.tissue_table[DENTINE, 0]
        r.render(r.proxy + d * (force / k), EYE, ZERO)
        n = int(r.tooth.removed.sum())
        removed.append(n - total)
        total = n
    return np.array(removed)


def test_removal_only_with_the_drill_on(dentine):
    r = Renderer(dentine)
    press(r, 2.0, 0.3)
    assert r.tooth.removed.sum() == 0
    assert r.wrench[2] == pytest.approx(2.0, rel=1e-3)
    r.tooth.set_drill(True, 200_000 * RPM)
    press(r, 2.0, 0.3)
    assert r.tooth.removed[DENTINE] > 0
    r.tooth.set_drill(False)
    before = r.tooth.removed.copy()
    press(r, 2.0, 0.3)
    assert np.array_equal(r.tooth.removed, before)
    r.tooth.set_drill(True, 0.0)  # on, but not turning: no removal
    press(r, 2.0, 0.3)
    assert np.array_equal(r.tooth.removed, before)


def removed_after(scene, force, speed, seconds=0.4, model=None):
    r = Renderer(scene, cutting=model)
    r.tooth.set_drill(True, speed)
    press(r, force, seconds)
    return int(r.tooth.removed.sum()), r


def test_rate_grows_with_force_and_speed(dentine):
    by_force = [removed_after(dentine, f, 200_000 * RPM)[0] for f in (0.5, 1.0, 2.0)]
    assert by_force[0] < by_force[1] < by_force[2]
    by_speed = [removed_after(dentine, 1.0, s * RPM)[0] for s in (50_000, 100_000, 200_000)]
    assert by_speed[0] < by_speed[1] < by_speed[2]
    # below the tissue's threshold nothing is cut
    assert removed_after(dentine, 0.05, 200_000 * RPM)[0] == 0


def test_feed_follows_the_removal_model(dentine):
    """Sunk deeper than its radius, the burr advances at Q / (pi r^2) of the model."""
    force, speed = 1.0, 100_000 * RPM
    r = Renderer(dentine)
    r.tooth.set_drill(True, speed)
    press(r, force, 0.05)
    z0 = r.proxy[2]
    press_on = 0
    k = r.tooth.tissue_table[DENTINE, 0]
    for _ in range(600):
        r.render(r.proxy + np.array([0, 0, -force / k]), EYE, ZERO)
        press_on += 1
    t = r.object_tissue = r.tooth.object.tissue('dentine')
    q = removal_rate(r.cutting, force, speed, R, t.hardness, t.threshold_force)
    feed = (z0 - r.proxy[2]) / (press_on * 1e-3)
    assert feed == pytest.approx(q / (np.pi * R**2), rel=0.05)


def test_tissues_cut_at_different_rates(tmp_path):
    got = {}
    for label in (ENAMEL, DENTINE, CARIES):
        scene = block_scene(tmp_path, slab(label), f'b{label}')
        got[label] = removed_after(scene, 1.0, 200_000 * RPM)[0]
    assert got[ENAMEL] < got[DENTINE] < got[CARIES]
    # and the harder tissue feels stiffer: enamel's contact stiffness is the largest
    r = Renderer(block_scene(tmp_path, slab(ENAMEL), 'e2'))
    press(r, 1.0, 0.05)
    k_enamel = r.tooth.dstate[1]
    r = Renderer(block_scene(tmp_path, slab(CARIES), 'c2'))
    press(r, 1.0, 0.05)
    assert k_enamel > 2.0 * r.tooth.dstate[1]


@pytest.mark.parametrize('speed', [0.0005, 0.002, 0.01, 0.05])
def test_no_pop_through_a_thin_wall(tmp_path, speed):
    """The burr pushed through a 0.3 mm wall (3 voxel layers) at 0.5-50 mm/s with the drill
    on: the burr never overlaps the remaining wall, and once engaged the force never drops
    to zero while wall remains under it (within r/2 of its axis)."""
    lab = np.zeros((50, 50, 3), np.uint8)
    lab[...] = DENTINE
    r = Renderer(block_scene(tmp_path, lab, f'wall{int(speed * 1e4)}'))
    r.tooth.set_drill(True, 200_000 * RPM)
    x = np.array([0.0, 0.0, R + 0.0005])
    v = np.array([0.0, 0.0, -speed])
    ts = r.tooth
    o, h = ts.volume.origin, ts.volume.spacing
    ii, jj = np.meshgrid(np.arange(50), np.arange(50), indexing='ij')
    under = np.hypot(o[0] + ii * h, o[1] + jj * h) < 0.5 * R
    engaged = broke = False
    for _ in range(int(0.004 / (speed * 1e-3)) + 20000):
        x = x + v * 1e-3
        w = r.render(x, EYE, v)
        f = np.linalg.norm(w[:3])
        wall = bool(np.any(ts.labels[under]))
        assert r.clearance(r.proxy)[0] >= -1e-6, 'the burr overlaps the wall'
        engaged |= f > 0.3
        if engaged and wall:
            assert f > 0.0, 'force dropped to zero while the wall exists'
        if not wall:
            broke = True
            break
    assert engaged and broke
    assert x[2] < r.proxy[2]  # the hand ran ahead of the burr: the wall held it back


def test_drill_off_wall_holds_at_any_speed(tmp_path):
    lab = np.zeros((40, 40, 3), np.uint8)
    lab[...] = ENAMEL
    r = Renderer(block_scene(tmp_path, lab, 'hold'))
    x = np.array([0.0, 0.0, R + 0.001])
    for _ in range(100):
        x[2] -= 1e-4  # 100 mm/s, ends 9 mm below the wall
        w = r.render(x, EYE, ZERO)
    assert r.clearance(r.proxy)[0] >= -1e-6
    assert r.proxy[2] > R + 0.4 * H  # resting on the top layer (between 4 voxel balls)
    assert w[2] == pytest.approx(r.settings.max_force)
    assert r.tooth.removed.sum() == 0


def test_force_continuity_while_cutting(tmp_path):
    """Cutting into a layered block (caries over dentine over enamel) at a steady hand speed:
    the largest force step between cycles stays within k (v + max feed) dt plus the tissue
    changes' rate-limited share, far below the 10+ N a voxel-popping renderer gives."""
    lab = np.zeros((50, 50, 40), np.uint8)
    lab[:, :, :24] = ENAMEL
    lab[:, :, 24:32] = DENTINE
    lab[:, :, 32:] = CARIES
    r = Renderer(block_scene(tmp_path, lab, 'layers'))
    r.tooth.set_drill(True, 200_000 * RPM)
    speed = 0.002
    x = touch(r)
    fz = []
    v = np.array([0.0, 0.0, -speed])
    for _ in range(1500):  # 3 mm of hand travel: the burr stays in the block
        x = x + v * 1e-3
        w = r.render(x, EYE, v)
        fz.append(np.linalg.norm(w[:3]))
    fz = np.array(fz)
    assert r.tooth.removed[CARIES] > 0 and r.tooth.removed[DENTINE] > 0
    k = r.tooth.tissue_table[1:, 0].max()
    bound = k * (speed + r.cutting.max_feed) * 1e-3 + 0.3
    assert np.abs(np.diff(fz)).max() <= bound
    assert r.tooth.dstate[17] <= bound  # the session's own measure
    assert fz[-1] > 0.0  # still cutting, in contact


def test_gingiva_is_not_removable_and_counts_as_forbidden(tmp_path):
    """A rigid, forbidden box whose top lies inside the bottom voxel layer of a thin tooth:
    drilling through the tooth stops on the box, which is never cut, and the contact is
    counted."""
    lab = np.zeros((40, 40, 2), np.uint8)
    lab[...] = CARIES
    box = {'name': 'gingiva', 'type': 'box', 'size': [0.01, 0.01, 0.002],
           'pose': {'position': [0.0, 0.0, -0.12e-3 - 0.001]}, 'stiffness': 1.0e4,
           'damping': 8.0, 'forbidden': True}  # fmt: skip
    r = Renderer(block_scene(tmp_path, lab, 'thin', extra=[box]))
    r.tooth.set_drill(True, 200_000 * RPM)
    press(r, 1.5, 1.0)
    assert r.tooth.removed[CARIES] > 0
    assert r.proxy[2] >= -0.12e-3 + R - 1e-6  # rests on the box top, 30 um into the layer
    assert r.tooth.dstate[13] > 0  # cuts refused: the box is in the way
    from virtual_env.score import drilling_score

    s = drilling_score(r.tooth)
    assert s['forbidden_contacts'] >= 1 and s['forbidden_contact_time_s'] > 0.1


def test_reset_restores_the_volume_bit_for_bit(dentine):
    r = Renderer(dentine)
    fresh = Renderer(dentine)
    lists = (fresh.tooth.brick_count.copy(), fresh.tooth.brick_items.copy(),
             fresh.tooth.slot.copy())  # fmt: skip
    r.tooth.set_drill(True, 200_000 * RPM)
    press(r, 2.0, 0.3)
    press(r, 2.0, 0.3, direction=(0.6, 0.0, -0.8))
    assert r.tooth.removed.sum() > 100
    r.tooth.reset()
    r.reset()
    assert np.array_equal(r.tooth.labels, dentine.objects[0].volume.labels)
    assert np.array_equal(r.tooth.brick_count, lists[0])
    for b, n in enumerate(lists[0]):  # the same surface voxels in the same order
        assert np.array_equal(r.tooth.brick_items[b, :n], lists[1][b, :n])
    assert np.all(r.tooth.radii == np.float32(H / 2))
    assert np.array_equal(r.tooth.slot, lists[2])
    assert r.tooth.removed.sum() == 0 and r.tooth.time == 0.0
    # and renders exactly as a fresh one
    fresh.tooth.set_drill(True, 200_000 * RPM)
    a, b = [], []
    for rr, out in ((r, a), (fresh, b)):
        x = np.array([0.0, 0.0, R + 0.0003])
        for _ in range(400):
            x[2] -= 2e-6
            out.append(rr.render(x, EYE, ZERO).copy())
    np.testing.assert_array_equal(np.array(a), np.array(b))


def test_save_load_round_trip_and_bad_state_files(dentine, tmp_path):
    r = Renderer(dentine)
    r.tooth.set_drill(True, 200_000 * RPM)
    press(r, 2.0, 0.3)
    path = tmp_path / 'state.npz'
    r.tooth.save(path)
    saved = r.tooth.labels.copy()
    counters = r.tooth.dstate.copy()
    press(r, 2.0, 0.3, xy=(0.001, 0.0))
    assert not np.array_equal(r.tooth.labels, saved)
    r.tooth.load(path)
    assert np.array_equal(r.tooth.labels, saved)
    np.testing.assert_array_equal(r.tooth.dstate, counters)
    # the surface lists follow the loaded labels: the burr rests on the loaded cavity floor
    other = Renderer(dentine)
    other.tooth.load(path)
    assert np.array_equal(other.tooth.brick_count, r.tooth.brick_count)
    current = r.tooth.labels.copy()
    grown = saved.copy()
    grown[0, 0, 0] = CARIES  # tissue this tooth never had there
    good = {'spacing': H, 'origin': r.tooth.volume.origin, 'radii': r.tooth.radii,
            'removed': r.tooth.removed, 'dstate': counters}  # fmt: skip
    bad_files = {
        'missing.npz': None,
        'grown.npz': {**good, 'labels': grown},
        'shape.npz': {**good, 'labels': saved[:10]},
        'moved.npz': {**good, 'labels': saved, 'origin': r.tooth.volume.origin + 0.01},
        'radii.npz': {**good, 'labels': saved, 'radii': r.tooth.radii * 3.0},
        'partial.npz': {'labels': saved},
    }
    for name, arrays in bad_files.items():
        p = tmp_path / name
        if arrays is not None:
            np.savez(p, **arrays)
        with pytest.raises(VolumeError, match=name):
            r.tooth.load(p)
        assert np.array_equal(r.tooth.labels, current)


def test_bad_drill_and_cutting_parameters(dentine):
    r = Renderer(dentine)
    for bad in (-1.0, float('nan'), float('inf'), 1e6):
        with pytest.raises(ValueError, match='burr speed'):
            r.tooth.set_drill(True, bad)
    assert not r.tooth.drill_on
    for kwargs in ({'wear_coefficient': -1.0}, {'max_feed': 0.0}, {'vibration_amplitude': 50.0},
                   {'stiffness_rate': float('nan')}):  # fmt: skip
        with pytest.raises(ValueError):
            CuttingModel(**kwargs)


def test_vibration_only_while_cutting(dentine):
    model = CuttingModel(vibration_amplitude=0.3, vibration_frequency=250.0)
    n, r = removed_after(dentine, 1.0, 200_000 * RPM, 0.2, model)
    fz = []
    k = r.tooth.dstate[1]
    for _ in range(40):
        r.render(r.proxy + np.array([0, 0, -1.0 / k]), EYE, ZERO)
        fz.append(r.wrench[2])
    assert np.ptp(fz) > 0.3  # +-0.3 N at 250 Hz on top of the push
    r.tooth.set_drill(False)
    fz = []
    for _ in range(40):
        r.render(r.proxy + np.array([0, 0, -1.0 / k]), EYE, ZERO)
        fz.append(r.wrench[2])
    assert np.ptp(fz[5:]) < 0.05


def test_removal_events_as_point_cloud_data(dentine):
    r = Renderer(dentine)
    r.tooth.set_drill(True, 200_000 * RPM)
    press(r, 2.0, 0.2)
    n = int(r.tooth.removed.sum())
    pts, labels = r.tooth.drain_events(max_events=10)
    assert len(pts) == 10 and r.tooth.events_pending == n - 10
    rest_pts, rest_labels = r.tooth.drain_events()
    pts, labels = np.vstack([pts, rest_pts]), np.concatenate([labels, rest_labels])
    assert len(pts) == n and np.all(labels == DENTINE)
    # every event is a voxel centre that is empty now and was dentine before
    from virtual_env.tissue import tissue_at

    assert np.all(tissue_at(r.tooth.volume, pts) == DENTINE)
    idx = np.rint((pts - r.tooth.volume.origin) / H).astype(int)
    assert np.all(r.tooth.labels[idx[:, 0], idx[:, 1], idx[:, 2]] == 0)
    # removed voxels lie within the burr's reach of its path (at most r + h/2 from an axis)
    assert np.all(np.hypot(pts[:, 0], pts[:, 1]) <= R + H)
    data = removal_cloud_data(pts, labels)
    assert len(data) == 16 * n
    back, back_labels = parse_removal_cloud(data)
    np.testing.assert_allclose(back, pts, atol=1e-7)
    np.testing.assert_array_equal(back_labels, labels)


@pytest.fixture(scope='module')
def sessions():
    from virtual_env.drill_session import run_sessions

    got = {}
    r, scores = run_sessions(on_class_1=lambda r, s: got.update(pulp=int(r.tooth.removed[PULP])))
    return r, scores, got['pulp']


def test_scripted_class_1_cavity_removes_the_caries_without_exposing_the_pulp(sessions):
    _, scores, pulp_removed = sessions
    s = scores['class_1']
    assert s['caries_removed_share'] > 0.95
    assert not s['pulp_exposed'] and s['pulp_exposure_time_s'] is None
    assert pulp_removed == 0 and s['removed_mm3']['pulp'] == 0.0
    assert s['forbidden_contacts'] == 0
    assert 0.5 < s['peak_force_n'] < 5.0
    assert s['healthy_removed_mm3'] > 0.0  # the access through the enamel


def test_scripted_too_deep_run_reports_the_pulp_exposure(sessions):
    r, scores, _ = sessions
    s, first = scores['too_deep'], scores['class_1']
    assert s['pulp_exposed'] and r.tooth.removed[PULP] > 0
    assert first['time_s'] < s['pulp_exposure_time_s'] < s['time_s']  # after the cavity


def test_session_problems_name_what_a_session_failed_to_show(sessions):
    from virtual_env.drill_session import session_problems

    _, scores, _ = sessions
    assert session_problems(scores) == []  # what make demo checks
    bad = {'class_1': dict(scores['class_1'], caries_removed_share=0.5, pulp_exposed=True,
                           pulp_exposure_time_s=3.0),
           'too_deep': dict(scores['too_deep'], pulp_exposed=False)}  # fmt: skip
    problems = session_problems(bad)
    assert len(problems) == 3 and '50%' in problems[0] and 'exposed' in problems[1]
