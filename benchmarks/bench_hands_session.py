"""The whole session with each hand of hands.yaml (issue 11's acceptance).

    python benchmarks/bench_hands_session.py [--scale 1.0] [--strategies ...]   # sourced

haptic_bringup's config/user_session.yaml (free-space moves in six DoF at 1, 0.5 and 0.3 s per
move, touching down on the 50 N/mm wall, pushing 2 s, letting go) through the session's
in-process graph (haptic_bringup.robustness.closed_loop: controller core as control_node
configures it with its identified calibration, the shipped mismatched simulated plant, the
wall rendered by virtual_env's renderer one cycle late), for computed_torque and
computed_torque_pi with the firm and the light grip; the released hand: nobody holds the tool
and it starts moving at 50 mm/s and 0.5 rad/s. Per run, from ground truth: the report's
stability verdict (haptic_tools.run_stability: bounded, no growing oscillation, at rest), the
largest felt force and oscillation, the contact force error while pushing, how long after the
release the device needs to come to rest (TCP speed below 1 mm/s from then on), and the
apparent mass per axis of the report's free-space fit.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import sys

import numpy as np

STRATEGIES = ('computed_torque', 'computed_torque_pi')
HANDS = ('firm', 'light', 'released')
REST_SPEED = 1e-3  # m/s
KICK = (0.03, -0.02, -0.03, 0.3, -0.2, 0.3)  # m/s, rad/s: the released device's start


def rest_time(series: dict) -> float | None:
    """Seconds from the hand's release (the last sample it feels anything; for a released
    hand the start) until the true TCP speed (|v| + 0.1 m |w|) stays below REST_SPEED; None if
    it never does."""
    from haptic_tools import free_space as fs

    felt = series['sim/interaction_wrench']
    pose = series['sim/true_pose']
    held = np.any(np.column_stack([felt.fields['force'], felt.fields['torque']]) != 0.0, axis=1)
    t_release = float(felt.t[np.nonzero(held)[0][-1]]) if held.any() else float(felt.t[0])
    kin = fs.tcp_kinematics(pose.t, pose.fields['position'], pose.fields['orientation'])
    speed = np.nan_to_num(kin.speed(), nan=0.0)
    moving = np.nonzero(speed >= REST_SPEED)[0]
    last = float(pose.t[moving[-1]]) if len(moving) else t_release
    if len(moving) and moving[-1] >= len(speed) - 2:
        return None
    return max(last - t_release, 0.0)


def run_session(strategy: str, hand: str, overrides: dict | None = None) -> dict:
    import yaml

    from haptic_bringup import robustness
    from haptic_bringup.session import script_duration, shipped_config
    from haptic_common.paths import package_file
    from haptic_driver.sim_device import SimConfig
    from haptic_tools import report

    hands = yaml.safe_load(package_file('haptic_model', 'config', 'hands.yaml').read_text())
    sim_config = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
    script = shipped_config('user_session.yaml')
    # 'session': the hand make demo simulates (haptic_model's user.yaml), else hands.yaml's.
    entry = None if hand == 'session' else hands['hands'][hand]
    released = hand != 'session' and entry is None
    duration = 3.0 if released else script_duration(script)
    run = robustness.Run(0, strategy, replace(sim_config, seed=5), str(script), 'wall',
                         duration, overrides,
                         hand=(robustness.USER_HAND if hand == 'session'
                               else robustness.hand_parameters(entry)),
                         initial_twist=KICK if released else None)
    series = robustness.closed_loop(run)
    res = report.analyse_series(series, report.Params(), strategy, 'wall')
    m = res['metrics']
    felt = series['sim/interaction_wrench'].fields['force']
    stability = res.get('stability') or {}
    return {
        'strategy': strategy, 'hand': hand, 'stable': m.get('stable'),
        'max_felt_force': float(np.linalg.norm(felt, axis=1).max()),
        'max_oscillation': stability.get('max_oscillation'),
        'growing_oscillation': stability.get('growing_oscillation'),
        'rest_after_release_s': rest_time(series),
        'contact_force_error_rms': m.get('contact_force_error_rms'),
        'contact_force_bias': m.get('contact_force_bias'),
        'apparent_mass': [(m.get('apparent_mass') or {}).get(a) for a in ('x', 'y', 'z')],
        'free_space_felt_force_rms': m.get('free_space_felt_force_rms'),
    }


def _num(x, fmt='.2f') -> str:
    return 'null' if x is None else format(x, fmt)


def table(rows: list[dict]) -> str:
    lines = ['| strategy | hand | stable | largest felt force [N] | largest oscillation > 10 Hz '
             '[N] | contact error RMS [N] | at rest after release [s] | apparent mass x / y / z '
             '[kg] |', '|---|---|---|---:|---:|---:|---:|---|']
    for r in rows:
        mass = ' / '.join(_num(v, '.3f') for v in r['apparent_mass'])
        lines.append(f'| {r["strategy"]} | {r["hand"]} | {"yes" if r["stable"] else "NO"} | '
                     f'{r["max_felt_force"]:.1f} | {_num(r["max_oscillation"])} | '
                     f'{_num(r["contact_force_error_rms"], ".3f")} | '
                     f'{_num(r["rest_after_release_s"])} | {mass} |')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--strategies', nargs='+', default=list(STRATEGIES))
    parser.add_argument('--hands', nargs='+', default=list(HANDS),
                        help="hands of hands.yaml, or 'session' (user.yaml, make demo's)")
    parser.add_argument('--scale', type=float, default=None,
                        help='inertia compensation in every direction (default: as shipped)')
    args = parser.parse_args(argv)
    overrides = None if args.scale is None else {
        'inertia_compensation': args.scale, 'rotational_inertia_compensation': args.scale}
    rows = []
    for strategy in args.strategies:
        for hand in args.hands:
            rows.append(run_session(strategy, hand, overrides))
            r = rows[-1]
            print(f'{strategy} {hand}: stable {r["stable"]}, rest {r["rest_after_release_s"]}',
                  flush=True)
    print(table(rows))
    return 0


def test_session_with_the_light_grip():
    """computed_torque_pi as shipped through the whole session with the light grip: stable,
    at rest within 1 s of the release."""
    r = run_session('computed_torque_pi', 'light')
    assert r['stable'], r
    assert r['rest_after_release_s'] is not None and r['rest_after_release_s'] <= 1.0, r



def test_session_push_on_the_wall_with_the_firm_grip():
    """computed_torque_pi as shipped, the firm grip through the whole session: the push on
    the wall feels the wall within 1.2 N RMS (the speed law alone in contact gave 2.22 N,
    README "Contact and friction"), stable, at rest after the release."""
    r = run_session('computed_torque_pi', 'firm')
    assert r['stable'], r
    assert r['contact_force_error_rms'] is not None and r['contact_force_error_rms'] <= 1.2, r
    assert r['rest_after_release_s'] is not None and r['rest_after_release_s'] <= 1.0, r

if __name__ == '__main__':
    sys.exit(main())
