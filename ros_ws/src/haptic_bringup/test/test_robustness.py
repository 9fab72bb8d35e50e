"""The robustness study: random plants, the in-process closed loop, its verdicts and output."""

import json

import numpy as np
import pytest
import yaml

from haptic_bringup import robustness as rb

# Fast x moves at two speeds (mass and static force separable), a push on the wall, the
# release and 1 s released: 4 s per run.
SCRIPT = {'intended_motion': {'reference': 'home', 'waypoints': [
    {'time': 0.3, 'position': [0, 0, 0], 'grip': 1.0},
    {'time': 0.6, 'position': [0.015, 0.0, 0.0]},
    {'time': 0.9, 'position': [0.0, 0.0, 0.0]},
    {'time': 1.4, 'position': [-0.015, 0.0, 0.0]},
    {'time': 1.9, 'position': [0.0, 0.0, 0.0]},
    {'time': 2.4, 'position': [0.0, 0.0, -0.010]},
    {'time': 2.8, 'active_force': [0.0, 0.0, -3.0]},
    {'time': 3.0, 'grip': 0.0, 'active_force': [0.0, 0.0, 0.0]},
    {'time': 4.0}]}}


@pytest.fixture(scope='module')
def script(tmp_path_factory):
    path = tmp_path_factory.mktemp('script') / 'short.yaml'
    path.write_text(yaml.safe_dump(SCRIPT))
    return path


def test_draws_are_reproducible_and_differ():
    a, b = rb.draw_configs(3, seed=5), rb.draw_configs(3, seed=5)
    assert a == b
    assert a[0] != a[1]
    assert rb.draw_configs(1, seed=6)[0] != a[0]


def test_a_stable_and_an_unstable_controller(script):
    """gravity_compensation on the shipped plant is stable; inertia compensation at 1.5 in
    every direction (haptic_model.stability: above ~1 with any hand), also kept on in contact
    (the contact fade would switch it off on the wall and let the released tool rest there)
    and with the earlier rotational virtual damping (0.01 N m s/rad: the shipped 0.03 keeps this
    unstable run bounded) is not, on every count."""
    from haptic_driver.sim_device import SimConfig

    base = SimConfig.from_yaml(rb._config('haptic_driver', 'driver.yaml'))
    good = rb.evaluate(rb.Run(0, 'gravity_compensation', base, str(script), 'wall', 4.0))
    assert good['stable'] and good['stability']['at_rest'] is True
    assert good['free_space_felt_force_rms'] > 0 and good['contact_force_error_rms'] > 0
    # Gravity compensation leaves the inertia: the shipped plant's M_xx at the TCP (0.88 kg).
    assert good['apparent_mass'][0] == pytest.approx(0.88, rel=0.1)
    assert good['apparent_mass'][1] is None  # y never moved
    bad = rb.evaluate(rb.Run(0, 'computed_torque', base, str(script), 'wall', 4.0,
                             {'inertia_compensation': 1.5,
                              'rotational_inertia_compensation': 1.5,
                              'rotational_virtual_damping': 0.01,
                              'contact_force_threshold': 100.0,
                              'contact_torque_threshold': 10.0}))
    st = bad['stability']
    assert not bad['stable']
    assert not st['bounded'] and st['growing_oscillation'] and st['at_rest'] is False


def test_orderings_count_the_draws():
    def draw(free, contact):
        return {s: {'free_space_felt_force_rms': f, 'contact_force_error_rms': c,
                    'stable': True} for s, f, c in zip(rb.STRATEGIES, free, contact,
                                                       strict=True)}

    per = [draw((10, 3, 1, 0.5), (10, 2, 1.5, 1.0)),   # everything in order
           draw((10, 3, 1, 1.5), (10, 2, 1.5, 1.0)),   # PI worse in free space
           draw((10, 0.5, 1, 0.4), (10, 2, 1.5, None))]  # gc below ct; contact undecided
    order = rb.orderings(per)
    assert order['counts'] == {'paper_free_space': 2, 'paper_contact': 2, 'paper_both': 1,
                               'gravity_compensation_between': 2, 'all_stable': 3}
    assert order['per_draw'][2]['paper_both'] is None


def test_study_writes_the_promised_format(script, tmp_path):
    """Two drawn devices, each identified first (the default), through two strategies."""
    strategies = ('open_loop', 'computed_torque_pi')
    results, details = rb.run_study(2, 0, 2, strategies, script, 'wall', None, tmp_path,
                                    progress=lambda _line: None)
    assert details['calibration'] == 'identified'
    with pytest.raises(ValueError, match='calibration'):
        rb.run_study(1, 0, 1, strategies, script, 'wall', None, tmp_path, calibration='guess')
    data = json.loads((tmp_path / 'robustness.json').read_text())
    assert data == json.loads(json.dumps(results))
    assert set(data) == {'draws', 'strategies'} and data['draws'] == 2
    assert set(data['strategies']) == set(strategies)
    for per in data['strategies'].values():
        assert set(per) == {'free_space_felt_force_rms', 'contact_force_error_rms',
                            'apparent_mass', 'stable'}
        assert all(len(v) == 2 for v in per.values())
        assert all(len(m) == 3 for m in per['apparent_mass'])
        assert all(isinstance(s, bool) for s in per['stable'])
        assert all(np.isfinite(v) for v in per['free_space_felt_force_rms'])
    # Open loop carries the weight (11 N): far above PI in free space, in both plants.
    ol, pi = (data['strategies'][s]['free_space_felt_force_rms'] for s in strategies)
    assert all(a > 3 * b for a, b in zip(ol, pi, strict=True))
    assert details['plants'][0] != details['plants'][1]
    assert (tmp_path / 'fig_robustness.png').stat().st_size > 1000
    md = (tmp_path / 'robustness.md').read_text()
    assert 'of 2 draws' in md and 'fig_robustness.png' in md
