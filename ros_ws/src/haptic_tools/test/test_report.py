"""Report on synthetic bags with known metrics, and on bags without ground truth or scene."""

import json
import math

import numpy as np
import pytest
import yaml

from haptic_tools import bag_io, report

RATE = 1000
F_WALL = 5.0
TAU = 0.1
T_ON, T_OFF = 1.0, 3.0
# strategy: (free-space felt force [N], contact overshoot amplitude [N], steady offset [N],
#            apparent mass along x [kg])
CASES = {'open_loop': (1.5, 4.0, 0.2, 0.85), 'gravity_compensation': (1.2, 3.0, 0.18, 0.85),
         'computed_torque': (1.0, 1.5, 0.15, 0.64), 'computed_torque_pi': (0.5, 0.5, 0.05, 0.6)}
# x moves at two speeds (0.3 and 0.5 s): a single speed cannot tell mass from a spring
X_MOVES = [(0.2, 0.3, 0.015), (0.5, 0.3, -0.015), (3.25, 0.35, 0.012), (3.6, 0.35, -0.012)]
Z_APPROACH = (0.8, 0.2)  # s: down to the wall (and back up after T_OFF)


def quintic(t, start, dur, dist):
    tau = np.clip((t - start) / dur, 0.0, 1.0)
    inside = (t > start) & (t < start + dur)
    return (dist * tau**3 * (10 - 15 * tau + 6 * tau**2),
            np.where(inside, dist * 30 * tau**2 * (1 - tau) ** 2 / dur, 0.0),
            np.where(inside, dist * (60 * tau - 180 * tau**2 + 120 * tau**3) / dur**2, 0.0))


def wall_height():
    from virtual_env.scene import resolve_scene

    wall = next(o for o in resolve_scene('wall').objects if hasattr(o, 'offset'))
    return float(wall.offset)


HOME = np.array([0.0, 0.0, 0.20881468525362276])
DEPTH = 0.0001  # m the burr is in the wall during contact


def true_motion(t):
    """True TCP position (n, 3), x velocity and x acceleration (exact, continuous)."""
    x, vx, ax = (np.zeros_like(t) for _ in range(3))
    for start, dur, dist in X_MOVES:
        q, dq, ddq = quintic(t, start, dur, dist)
        x, vx, ax = x + q, vx + dq, ax + ddq
    drop = HOME[2] - (wall_height() + 0.001 - DEPTH)
    z = HOME[2] - quintic(t, *Z_APPROACH, drop)[0] + quintic(t, T_OFF, 0.2, drop)[0]
    return np.column_stack([x, np.zeros_like(t), z]), vx, ax


def expected(case):
    free, amp, off, _mass = case
    f_own = F_WALL + off
    return {'contact_force_error_rms': off, 'contact_force_bias': off,
            'contact_overshoot': amp / f_own,
            'settling_time': TAU * math.log(amp / (0.05 * f_own))}


def write_session(path, case, strategy=None, ground_truth=True, scene='wall',
                  measured_offset=(0.0, 0.0, 0.0), device=None):
    """4 s at 1 kHz: free x moves (0-1 s, 3-4 s), wall contact with Fe_z = 5 N (1-3 s).

    The felt force is the mean over each period of -(m a_x) along x plus `free` along z in
    free space (what the simulator reports), the step response in contact."""
    free, amp, off, mass = case
    t = 1.0 + np.arange(1, 4 * RATE + 1) / RATE
    rel = t - 1.0
    sub = (np.arange(len(t))[:, None] + (np.arange(10) + 0.5)[None, :] / 10) / RATE
    _, _, a_fine = true_motion(sub.ravel())
    ax_mean = a_fine.reshape(len(t), 10).mean(axis=1)
    pos, _, _ = true_motion(rel)
    contact = (rel >= T_ON) & (rel < T_OFF)
    weight = device.weight if device is not None and report.GRAVITY_FEEDFORWARD.get(strategy) \
        else 0.0
    custom = {'strategy': strategy} if strategy else None
    with bag_io.BagWriter(path, custom_data=custom) as w:
        for k, tk in enumerate(rel):
            ns = int(round(t[k] * 1e9))
            fe = (0.0, 0.0, F_WALL if contact[k] else 0.0)
            if contact[k]:
                fh = (0.0, 0.0, F_WALL + amp * math.exp(-(tk - T_ON) / TAU) + off)
            else:
                fh = (-mass * ax_mean[k], 0.0, free)
            fm = (0.0, 0.0, fe[2] + weight + (0.02 if contact[k] else 0.01))
            w.write('/servo_cf', ns, bag_io.wrench_stamped(ns, fe))
            w.write('/measured_cf', ns, bag_io.wrench_stamped(ns, fm))
            w.write('/measured_cp', ns, bag_io.pose_stamped(ns, pos[k] + measured_offset))
            if ground_truth:
                w.write('/sim/interaction_wrench', ns, bag_io.wrench_stamped(ns, fh))
                w.write('/sim/true_pose', ns, bag_io.pose_stamped(ns, pos[k]))
    if scene:
        (path / bag_io.SESSION_FILE).write_text(yaml.safe_dump({'scene': scene}))
    return path


def expected_free_rms(case):
    """RMS |Fh| over the free-space move samples: a DoF moving faster than 3 mm/s, the burr
    more than 0.5 mm from the wall and not within 50 ms of that (the z approach moves too)."""
    free, _amp, _off, mass = case
    rel = np.arange(1, 4 * RATE + 1) / RATE
    sub = (np.arange(len(rel))[:, None] + (np.arange(10) + 0.5)[None, :] / 10) / RATE
    _, vx_f, ax_f = true_motion(sub.ravel())
    vx = vx_f.reshape(len(rel), 10).mean(axis=1)
    ax = ax_f.reshape(len(rel), 10).mean(axis=1)
    z = true_motion(rel)[0][:, 2]
    vz = np.r_[0.0, np.diff(z)] * RATE
    near = z - (wall_height() + 0.001) < 0.0005
    near = np.convolve(near, np.ones(101), mode='same') > 0  # +-50 ms
    moving = ((np.abs(vx) > 0.003) | (np.abs(vz) > 0.003)) & ~near
    return float(np.sqrt(np.mean(free**2 + (mass * ax[moving]) ** 2)))


@pytest.fixture(scope='module')
def sessions(tmp_path_factory, device):
    root = tmp_path_factory.mktemp('bags')
    for name, case in CASES.items():
        offset = (0.0, 0.0, -0.02) if name == 'open_loop' else (0.0, 0.0, 0.0)
        write_session(root / f'session_{name}', case, strategy=name, measured_offset=offset,
                      device=device)
    return root


@pytest.fixture(scope='module')
def results(sessions, tmp_path_factory):
    out = tmp_path_factory.mktemp('results')
    assert report.main(['--bags', str(sessions), '--out', str(out)]) == 0
    return out, json.loads((out / 'metrics.json').read_text())['strategies']


def test_contact_metrics_match_known_signals(results):
    _, metrics = results
    assert set(metrics) == set(CASES)
    for name, case in CASES.items():
        m = metrics[name]
        for key, value in expected(case).items():
            assert m[key] == pytest.approx(value, rel=0.02, abs=2e-3), (name, key)
        assert m['contact_episodes'] == 1
        assert m['contact_reference_force'] == pytest.approx(F_WALL)
        # Fm is Fe + the weight the gravity feed-forward holds + 0.02 N in contact: the
        # baseline G(X) is exactly the device weight for a pure translation (m g along z).
        assert m['device_contact_force_error_rms'] == pytest.approx(0.02, abs=1e-4), name
        assert m['device_contact_force_bias'] == pytest.approx(0.02, abs=1e-4), name
        assert m['device_contact_overshoot'] == pytest.approx(0.0, abs=1e-4)
        assert m['device_settling_time'] == 0.0
        # A constant Fm in free space does not vary: the compensation at rest, no effort.
        assert m['free_space_device_force_rms'] == pytest.approx(0.0, abs=1e-6)
        assert m['recorder_drops'] is None and 'recorder_drops' in m['null_reasons']
        assert m['stable'] is True


def test_free_space_metrics_from_ground_truth(results):
    out, metrics = results
    for name, case in CASES.items():
        m = metrics[name]
        # open_loop's measured_cp claims 20 mm into the wall all along: free space and moves
        # come from the true pose, so nothing changes.
        assert m['free_space_felt_force_rms'] == pytest.approx(expected_free_rms(case),
                                                               rel=0.03), name
        assert m['apparent_mass']['x'] == pytest.approx(case[3], rel=0.02), name
        assert m['apparent_mass']['y'] is None
        assert 'apparent_mass.y' in m['null_reasons']
        assert 'not excited' in m['null_reasons']['apparent_inertia.rz']
        assert m['free_space_moves'] >= 4
        assert {mv['speed_class'] for mv in m['moves'] if mv['axes'] == ['x']} == \
            {'under 0.4 s'}
        assert m['felt_rms_by_speed']['under 0.4 s']['axis']['x'] > 0
        assert (out / f'fig_{name}.png').stat().st_size > 1000
    md = (out / 'report.md').read_text()
    assert 'holds on every felt-force metric' in md
    baseline = md.split('Free space, open_loop > gravity_compensation > computed_torque:')[1]
    line = next(x for x in baseline.splitlines() if x.startswith('- `free_space_felt_force'))
    assert line.endswith('ordering holds.'), line
    for fig in ('fig_contact_comparison.png', 'fig_apparent_dynamics.png',
                'fig_felt_by_speed.png'):
        assert fig in md and (out / fig).exists()
    assert '| x | mass [kg] |' in md
    assert 'TODO' not in md and 'placeholder' not in md.lower()


def test_bag_without_ground_truth(tmp_path, device):
    bag = write_session(tmp_path / 'device_run', CASES['computed_torque'],
                        strategy='computed_torque_pi', ground_truth=False, device=device)
    out = tmp_path / 'results'
    report.main(['--bag', f'computed_torque_pi={bag}', '--out', str(out)])
    m = json.loads((out / 'metrics.json').read_text())['strategies']['computed_torque_pi']
    for key in report.ORDER_METRICS + ('apparent_mass', 'stable'):
        assert m[key] is None
        assert 'sim/interaction_wrench' in m['null_reasons'][key]
    # Without ground truth the contact is Fe's alone; the device side still has its baseline.
    assert m['device_contact_force_error_rms'] == pytest.approx(0.02, abs=1e-4)
    assert m['device_force_tracking_rms'] > 0
    md = (out / 'report.md').read_text()
    assert 'not decidable' in md
    assert report.NO_FELT in md


def test_scene_unknown_nulls_free_space_and_scene_option(tmp_path, device):
    case = CASES['computed_torque']
    bag = write_session(tmp_path / 'no_scene', case, strategy='computed_torque', scene=None,
                        device=device)
    res = report.analyse(bag, report.Params())
    assert res['metrics']['free_space_felt_force_rms'] is None
    assert 'scene unknown' in res['null_reasons']['apparent_mass']
    assert res['metrics']['contact_force_error_rms'] == pytest.approx(case[2], rel=0.02)
    res = report.analyse(bag, report.Params(), scene='wall')
    assert res['metrics']['apparent_mass']['x'] == pytest.approx(case[3], rel=0.02)


def test_unknown_strategy_has_no_device_baseline(tmp_path):
    bag = write_session(tmp_path / 'mystery', CASES['open_loop'], strategy='mystery')
    res = report.analyse(bag, report.Params())
    assert res['metrics']['device_contact_force_error_rms'] is None
    assert 'unknown' in res['null_reasons']['device_contact_force_error_rms']
    assert res['metrics']['contact_force_error_rms'] is not None


def test_ordering_violation_is_reported():
    res = {s: {'metrics': {'free_space_felt_force_rms': v}} for s, v in
           zip(report.STRATEGIES, (2.0, 1.0, 0.5, 0.9), strict=True)}
    lines, verdict = report.ordering(res, ('free_space_felt_force_rms',))
    assert verdict == {'free_space_felt_force_rms': False}
    assert 'computed_torque_pi is not better than computed_torque' in lines[0]
    _, verdict = report.ordering(res, ('free_space_felt_force_rms',), report.BASELINE_CHAIN)
    assert verdict == {'free_space_felt_force_rms': True}
    text = ' '.join(report.discussion(res, verdict, {}))
    assert 'raises the free-space felt force' in text
    assert 'Gravity compensation alone' in text


def test_step_response_and_episodes():
    t = np.arange(0, 1, 1e-3)
    y = 1.0 + 0.5 * np.exp(-t / 0.05)
    over, settle = report.step_response(t, y, 1.0, 0.05)
    assert over == pytest.approx(0.5)
    assert settle == pytest.approx(0.05 * math.log(10), abs=1.5e-3)
    assert report.step_response(t, 1 + 0.2 * np.sin(40 * t), 1.0, 0.05)[1] is None
    active = (t > 0.1) & (t < 0.5) & ~((t > 0.3) & (t < 0.32))
    assert report.episodes(t, active, 0.2) == [(101, 500)]
    assert report.strategy_from_name(bag_io.Path('x_computed_torque_pi_3')) == \
        'computed_torque_pi'
    assert report.strategy_from_name(bag_io.Path('run_gravity_compensation')) == \
        'gravity_compensation'
