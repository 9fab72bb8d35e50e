"""Tests of haptic_model.identify_user: recovery of known impedances, flags, CSV errors."""

import json
import math
import subprocess
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy import signal

from haptic_model.identify_user import (
    IdentificationError,
    UserModelFit,
    excitation_current,
    fit_user_model,
    main,
)

FS = 1000.0  # Hz, the paper's sample rate
OVERSAMPLE = 10  # simulate at 10 kHz, sample every 10th point


def simulate(M, d, k, *, duration=10.0, f_min=0.5, f_max=40.0, amplitude=5.0, noise=0.0,
             seed=0, kind='multisine'):
    """Exact response of M a + d v + k x = F to a piecewise-linear F on a fine grid."""
    h = 1.0 / (FS * OVERSAMPLE)
    t = np.arange(0.0, duration + h / 2, h)
    F = excitation_current(t, amplitude=amplitude, f_min=f_min, f_max=f_max,
                           duration=duration, kind=kind)
    A = np.array([[0.0, 1.0], [-k / M, -d / M]])
    sysd = signal.cont2discrete((A, np.array([[0.0], [1.0 / M]]), np.array([[0.0, 1.0]]),
                                 np.zeros((1, 1))), h, method='foh')
    num, den = signal.ss2tf(*sysd[:4])
    v = signal.lfilter(num[0], den, F)  # zero initial state: device at rest
    t, F, v = t[::OVERSAMPLE], F[::OVERSAMPLE], v[::OVERSAMPLE]
    rng = np.random.default_rng(seed)
    F = F + noise * F.std() * rng.standard_normal(F.size)
    v = v + noise * v.std() * rng.standard_normal(v.size)
    return t, F, v


def test_recovers_all_three_when_mass_is_large():
    # Device + hand 0.6 kg: the inertial term is ~3 % of the force below 40 Hz.
    t, F, v = simulate(0.6, 1500.0, 14000.0, noise=0.01)
    fit = fit_user_model(t, F, v)
    assert isinstance(fit, UserModelFit)
    assert fit.mass == pytest.approx(0.6, rel=0.03)
    assert fit.damping == pytest.approx(1500.0, rel=0.01)
    assert fit.stiffness == pytest.approx(14000.0, rel=0.01)
    assert fit.identifiable == {'mass': True, 'damping': True, 'stiffness': True}
    assert fit.r_squared > 0.999
    for name in ('mass', 'damping', 'stiffness'):
        # The HAC standard errors are honest: truth within 4 sigma.
        truth = {'mass': 0.6, 'damping': 1500.0, 'stiffness': 14000.0}[name]
        assert abs(getattr(fit, name) - truth) < 4 * fit.std_error[name]


def test_papers_hand_mass_is_not_identifiable():
    # Mh / dh = 33 us: the hand's inertia is < 0.3 % of the force in a 0.5-40 Hz excitation.
    t, F, v = simulate(0.05, 1500.0, 14000.0, noise=0.01)
    fit = fit_user_model(t, F, v)
    assert fit.identifiable == {'mass': False, 'damping': True, 'stiffness': True}
    assert fit.term_fraction['mass'] < 0.01
    assert fit.damping == pytest.approx(1500.0, rel=0.01)
    assert fit.stiffness == pytest.approx(14000.0, rel=0.01)


def test_device_mass_is_subtracted_and_hand_mass_flagged():
    t, F, v = simulate(0.55 + 0.05, 1500.0, 14000.0, noise=0.01)
    fit = fit_user_model(t, F, v, device_mass=0.55)
    assert fit.total_mass == pytest.approx(0.6, rel=0.03)
    assert fit.mass == pytest.approx(fit.total_mass - 0.55)
    assert fit.device_mass == 0.55
    assert not fit.identifiable['mass']


@settings(max_examples=5, deadline=None)
@given(st.floats(0.3, 2.0), st.floats(500.0, 3000.0), st.floats(5000.0, 30000.0))
def test_noise_free_recovery(M, d, k):
    t, F, v = simulate(M, d, k, duration=6.0, f_min=1.0, f_max=40.0, kind='chirp')
    fit = fit_user_model(t, F, v)
    assert fit.mass == pytest.approx(M, rel=0.02)
    assert fit.damping == pytest.approx(d, rel=0.002)
    assert fit.stiffness == pytest.approx(k, rel=0.005)


def test_robust_to_spikes():
    t, F, v = simulate(0.6, 1500.0, 14000.0, noise=0.005)
    F[::997] += 50.0 * F.std()  # encoder/ADC glitches
    fit = fit_user_model(t, F, v)
    assert fit.damping == pytest.approx(1500.0, rel=0.01)
    assert fit.stiffness == pytest.approx(14000.0, rel=0.02)


def test_excitation_shapes():
    t = np.arange(0.0, 10.0, 1e-3)
    for kind in ('multisine', 'chirp'):
        y = excitation_current(t, amplitude=2.0, kind=kind)
        assert np.abs(y).max() <= 2.0 + 1e-9 and np.abs(y).max() > 1.0
        assert y[0] == 0.0 and abs(y[-1]) < 1e-3  # fades in and out: starts at rest
    assert excitation_current(-1.0) == 0.0 and isinstance(excitation_current(1.0), float)
    with pytest.raises(ValueError):
        excitation_current(t, kind='square')


def test_fit_rejects_unusable_data():
    t = np.arange(200) * 1e-3
    with pytest.raises(IdentificationError, match='constant'):
        fit_user_model(t, np.zeros(200), np.zeros(200))
    with pytest.raises(IdentificationError, match='samples'):
        fit_user_model(t[:20], t[:20], t[:20])
    with pytest.raises(IdentificationError, match='lengths'):
        fit_user_model(t, t, t[:-1])


def _write(path, t, F, v, header='time,force,velocity'):
    rows = [header] + [f'{a:.17g},{b:.17g},{c:.17g}' for a, b, c in zip(t, F, v, strict=True)]
    path.write_text('\n'.join(rows) + '\n')
    return path


def test_cli_prints_one_json_object(tmp_path, capsys):
    t, F, v = simulate(0.6, 1500.0, 14000.0, duration=4.0, f_min=1.0, noise=0.01)
    path = _write(tmp_path / 'rec.csv', t, F, v)
    assert main(['--csv', str(path), '--device-mass', '0.55']) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {'mass', 'damping', 'stiffness', 'r_squared', 'rms_residual',
                        'std_error', 'identifiable'}
    assert out['damping'] == pytest.approx(1500.0, rel=0.02)
    assert out['device_mass'] == 0.55


def test_cli_module_entry_point(tmp_path):
    t, F, v = simulate(0.6, 1500.0, 14000.0, duration=2.0, f_min=1.0)
    path = _write(tmp_path / 'rec.csv', t, F, v, header='TIME, Force ,velocity')
    done = subprocess.run([sys.executable, '-m', 'haptic_model.identify_user', '--csv',
                           str(path)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)['stiffness'] == pytest.approx(14000.0, rel=0.05)


def _bad_cases():
    t = np.arange(300) * 1e-3
    F = np.sin(40 * t)
    v = np.cos(40 * t)
    yield 'missing', 'time,force\n0,1\n', "missing column(s) ['velocity']"
    rows = ['time,force,velocity'] + [f'{a},{b},{c}' for a, b, c in zip(t, F, v, strict=True)]
    r = list(rows)
    r[5] = '0.001,1,1'
    yield 'nonmono', '\n'.join(r), "row 6, column 'time'"
    r = list(rows)
    r[10] = f'{t[9]},nan,1'
    yield 'nan', '\n'.join(r), "row 11, column 'force'"
    r = list(rows)
    r[12] = f'{t[11]},1,abc'
    yield 'text', '\n'.join(r), "row 13, column 'velocity'"
    yield 'short', '\n'.join(rows[:20]), '19 data rows'
    r = rows[:100] + [f'{a + 1.0},{b},{c}' for a, b, c in zip(t[99:], F[99:], v[99:],
                                                              strict=True)]
    yield 'gap', '\n'.join(r), "row 101, column 'time'"
    yield 'empty', '', 'empty'


@pytest.mark.parametrize('name,text,match', list(_bad_cases()), ids=lambda x: str(x)[:8])
def test_cli_bad_csv_exits_2_naming_the_problem(tmp_path, capsys, name, text, match):
    path = tmp_path / f'{name}.csv'
    path.write_text(text)
    assert main(['--csv', str(path)]) == 2
    err = capsys.readouterr().err
    assert match in err and f'{name}.csv' in err


def test_cli_missing_file_and_bad_arguments(tmp_path, capsys):
    assert main(['--csv', str(tmp_path / 'nope.csv')]) == 2
    assert 'nope.csv' in capsys.readouterr().err
    assert main([]) == 2
    assert main(['--csv', 'x.csv', '--device-mass', '-1']) == 2
    assert 'device-mass' in capsys.readouterr().err


def test_lowpass_removes_quantisation_bias():
    """Velocity differenced from 0.01 mm encoders: the same low-pass on F and v fixes M and k."""
    t, F, v = simulate(0.9, 1500.0, 14000.0, amplitude=20.0)
    x = np.round(np.cumsum(v) / FS / 1e-5) * 1e-5  # quantised position
    v_encoder = np.r_[0.0, np.diff(x) * FS]
    raw = fit_user_model(t, F, v_encoder)
    filtered = fit_user_model(t, F, v_encoder, lowpass_hz=80.0)
    assert abs(filtered.total_mass - 0.9) < abs(raw.total_mass - 0.9)
    assert filtered.stiffness == pytest.approx(14000.0, rel=0.02)
    assert filtered.damping == pytest.approx(1500.0, rel=0.02)


@pytest.mark.parametrize('lowpass', [-1.0, 500.0, float('nan')])
def test_bad_lowpass_is_rejected(lowpass):
    t, F, v = simulate(0.6, 1500.0, 14000.0, duration=2.0)
    with pytest.raises(IdentificationError, match='lowpass'):
        fit_user_model(t, F, v, lowpass_hz=lowpass)


def _simulate_with_coulomb(M, d, k, coulomb, width, duration=6.0, amplitude=20.0):
    """M a + d v + k x + Fc tanh(v / width) = F, semi-implicit Euler at 20 kHz."""
    h = 1.0 / (FS * 20)
    t = np.arange(0.0, duration, h)
    F = excitation_current(t, amplitude=amplitude, duration=duration)
    x = v = 0.0
    vs = np.empty(t.size)
    for n, force in enumerate(F.tolist()):
        v += h / M * (force - d * v - k * x - coulomb * math.tanh(v / width))
        x += h * v
        vs[n] = v
    return t[::20], F[::20], vs[::20]


def test_coulomb_term_takes_the_friction_off_the_damping():
    """Issue 10: the device's Coulomb friction, fitted linearly, is extra damping."""
    t, F, v = _simulate_with_coulomb(0.9, 1500.0, 14000.0, coulomb=1.0, width=0.0005)
    linear = fit_user_model(t, F, v, device_mass=0.85)
    with_term = fit_user_model(t, F, v, device_mass=0.85, coulomb_velocity=0.0005)
    assert linear.damping > 1.1 * 1500.0 and linear.coulomb_force == 0.0
    assert with_term.damping == pytest.approx(1500.0, rel=0.02)
    assert with_term.stiffness == pytest.approx(14000.0, rel=0.02)
    assert with_term.coulomb_force == pytest.approx(1.0, rel=0.05)
    assert with_term.std_error['coulomb'] < 0.05
    with pytest.raises(IdentificationError, match='coulomb velocity'):
        fit_user_model(t, F, v, coulomb_velocity=-1.0)
