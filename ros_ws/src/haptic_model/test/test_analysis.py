"""The dynamic-analysis command: its decomposition adds up and it writes what it says."""

import json

import numpy as np

from haptic_model import inverse_dynamics
from haptic_model.analysis import main, run_speed
from haptic_model.trajectory import QuinticMotion

from .conftest import CONFIG


def test_parts_add_up_to_the_full_model(device):
    result = run_speed(device, 0.5)
    from haptic_model.analysis import MOTION_END, MOTION_START

    motion = QuinticMotion(device.home_pose, MOTION_START, MOTION_END, 0.5)
    for k in (0, 120, 250, 400):
        full = inverse_dynamics(device, *motion.sample(result.time_s[k]))
        np.testing.assert_allclose(result.total_n[k], full, atol=1e-10)
    # Faster motion, larger inertial and velocity-product shares.
    slow = run_speed(device, 2.0)
    assert np.max(result.share(result.inertial_n, 'peak')) > np.max(
        slow.share(slow.inertial_n, 'peak')
    )
    assert np.max(result.share(result.velocity_product_n, 'rms')) > np.max(
        slow.share(slow.velocity_product_n, 'rms')
    )


def test_command_writes_table_json_and_plots(tmp_path, capsys):
    assert main(['--config', str(CONFIG), '--out', str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert 'Coriolis/centrifugal peak share' in printed
    report = json.loads((tmp_path / 'analysis.json').read_text())
    assert set(report['speeds']) == {'2', '1', '0.5', '0.3'}
    assert 0.0 <= report['lumping_fraction_fit'] <= 1.0
    assert isinstance(report['paper_conclusion_holds'], bool)
    for name in (
        'fig3_platform_position',
        'fig4_platform_velocity',
        'fig5_actuator_position',
        'fig6_actuator_force',
    ):
        assert (tmp_path / f'{name}.png').stat().st_size > 10_000
