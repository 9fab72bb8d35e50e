"""Report on synthetic bags with known metrics, and on a bag without ground truth."""

import json
import math

import numpy as np
import pytest

from haptic_tools import bag_io, report

RATE = 1000
F_WALL = 5.0
TAU = 0.1
# strategy: (free-space felt force scale [N], contact overshoot amplitude [N], steady offset [N])
CASES = {'open_loop': (1.5, 4.0, 0.2), 'computed_torque': (1.0, 1.5, 0.15),
         'computed_torque_pi': (0.5, 0.5, 0.05)}


def expected(case):
    free, amp, off = case
    return {'free_space_felt_force_rms': free, 'contact_force_error_rms': off,
            'contact_overshoot': (amp + off) / F_WALL,
            'settling_time': TAU * math.log(amp / (0.05 * F_WALL - off))}


def write_session(path, case, strategy=None, ground_truth=True):
    """4 s: free motion in x (0-1 s, 3-4 s), wall contact with Fe_z = 5 N (1-3 s)."""
    free, amp, off = case
    custom = {'strategy': strategy} if strategy else None
    with bag_io.BagWriter(path, custom_data=custom) as w:
        for k in range(4 * RATE):
            t = k / RATE
            ns = 1_000_000_000 + k * 1_000_000
            contact = 1.0 <= t < 3.0
            fe = (0.0, 0.0, F_WALL if contact else 0.0)
            if contact:
                fh = (0.0, 0.0, F_WALL + amp * math.exp(-(t - 1.0) / TAU) + off)
                v = (0.0, 0.0, 0.0)
            else:
                fh = (0.6 * free, 0.0, 0.8 * free)     # |fh| = free
                v = (0.05, 0.0, 0.0)
            fm = (0.0, 0.0, fe[2] + (0.02 if contact else 0.01))
            w.write('/servo_cf', ns, bag_io.wrench_stamped(ns, fe))
            w.write('/measured_cf', ns, bag_io.wrench_stamped(ns, fm))
            w.write('/measured_cv', ns, bag_io.twist_stamped(ns, v))
            if k % 10 == 0:
                w.write('/measured_cp', ns, bag_io.pose_stamped(ns, (0.05 * t, 0, 0.1)))
            if ground_truth:
                w.write('/sim/interaction_wrench', ns, bag_io.wrench_stamped(ns, fh))
    return path


@pytest.fixture(scope='module')
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp('bags')
    for name, case in CASES.items():
        write_session(root / f'session_{name}', case, strategy=name)
    return root


def test_metrics_match_known_signals(sessions, tmp_path):
    out = tmp_path / 'results'
    assert report.main(['--bags', str(sessions), '--out', str(out)]) == 0
    metrics = json.loads((out / 'metrics.json').read_text())['strategies']
    assert set(metrics) == set(CASES)
    for name, case in CASES.items():
        m = metrics[name]
        for key, value in expected(case).items():
            assert m[key] == pytest.approx(value, rel=0.02, abs=2e-3), (name, key)
        assert m['contact_episodes'] == 1
        assert m['contact_reference_force'] == pytest.approx(F_WALL)
        # Fm is 0.01 N above Fe before contact (its rest baseline) and 0.02 N in contact.
        assert m['device_contact_force_error_rms'] == pytest.approx(0.01, abs=1e-6)
        # A constant Fm in free space does not vary: the compensation at rest, no effort.
        assert m['free_space_device_force_rms'] == pytest.approx(0.0, abs=1e-6)
        assert m['device_contact_overshoot'] == pytest.approx(0.002, abs=1e-6)  # 0.01 N / F_ss
        assert m['device_settling_time'] == 0.0
        assert m['recorder_drops'] is None and 'recorder_drops' in m['null_reasons']
        assert (out / f'fig_{name}.png').stat().st_size > 1000
    md = (out / 'report.md').read_text()
    assert 'holds on every felt-force metric' in md
    assert 'fig_contact_comparison.png' in md and (out / 'fig_contact_comparison.png').exists()
    assert 'TODO' not in md and 'placeholder' not in md.lower()


def test_bag_without_ground_truth(tmp_path):
    bag = write_session(tmp_path / 'device_run', CASES['computed_torque'], ground_truth=False)
    out = tmp_path / 'results'
    report.main(['--bag', f'computed_torque_pi={bag}', '--out', str(out)])
    m = json.loads((out / 'metrics.json').read_text())['strategies']['computed_torque_pi']
    for key in report.ORDER_METRICS:
        assert m[key] is None
        assert 'sim/interaction_wrench' in m['null_reasons'][key]
    assert m['device_contact_force_error_rms'] == pytest.approx(0.01, abs=1e-6)  # see above
    assert m['device_force_tracking_rms'] > 0
    md = (out / 'report.md').read_text()
    assert 'not decidable' in md
    assert report.NO_FELT in md


def test_ordering_violation_is_reported():
    res = {s: {'metrics': {'free_space_felt_force_rms': v}} for s, v in
           zip(report.STRATEGIES, (2.0, 0.5, 0.9), strict=True)}
    lines, verdict = report.ordering(res, ('free_space_felt_force_rms',))
    assert verdict == {'free_space_felt_force_rms': False}
    assert 'computed_torque_pi is not better than computed_torque' in lines[0]
    text = ' '.join(report.discussion(res, verdict, {}))
    assert 'raises the free-space felt force' in text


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
