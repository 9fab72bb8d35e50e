"""Apparent mass and felt force on fast free-space moves the repository does not ship (issue 11).

    python benchmarks/bench_transparency.py [--seeds 3] [--first-seed 1000] [--hand firm]

A held-out motion generator (:func:`held_out_script`: random order of the six DoF, random
sign, reach and start pose, 12-24 mm or 0.12-0.2 rad out and back at 0.3 s per move, the
duration drawn in 0.25-0.35 s so that acceleration and position are not collinear in the fit)
drives the session's in-process graph (haptic_bringup.robustness.closed_loop: the controller
core as control_node configures it, the shipped mismatched simulated plant, the wall scene
rendered by virtual_env's renderer) for each strategy. The apparent dynamics are the report's
(haptic_tools.report.analyse_series -> haptic_tools.free_space: per DoF a least-squares fit
of the ground-truth felt wrench against the true TCP acceleration, velocity, Coulomb term and
pose over the moves found in the true motion), the felt force RMS the report's
``free_space_felt_force_rms`` (over the moves). The table gives both and their ratio to open
loop; issue 11 asks <= 30 % (apparent mass along every axis) and <= 20 % (felt force) for
computed_torque_pi. ``test_transparency_held_out_moves`` (``make bench``) checks one script.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
import tempfile

import numpy as np

AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
STRATEGIES = ('open_loop', 'gravity_compensation', 'computed_torque', 'computed_torque_pi')
SCENE = 'wall'  # 10 mm below home: z moves go up


def _fit_params():
    from haptic_tools.free_space import FreeSpaceParams

    # The report's fit, but a value near zero (a compensated DoF) is kept with its standard
    # error instead of being nulled for a large relative error; separability still counts.
    return FreeSpaceParams(max_relative_stderr=math.inf)


def held_out_script(seed: int, move_s: float = 0.3, spread_s: float = 0.05, rounds: int = 2,
                    grip: float = 1.0) -> dict:
    """An intended-motion script of fast out-and-back moves, ``rounds`` times each DoF in a
    random order; each move starts from a random pose near home (+-5 mm, z 0..5 mm, +-0.03 rad)
    reached slowly, goes 12-24 mm (0.12-0.2 rad) along one DoF with a random sign (z: up, the
    wall is below) in ``move_s`` +- ``spread_s`` and back, with random holds."""
    rng = np.random.default_rng(seed)
    t = 0.8
    waypoints = [{'time': t, 'position': [0.0, 0.0, 0.0], 'orientation': [0.0, 0.0, 0.0],
                  'grip': grip, 'active_force': [0.0, 0.0, 0.0]}]
    for _ in range(rounds):
        for axis in rng.permutation(6):
            base_p = rng.uniform([-0.005, -0.005, 0.0], [0.005, 0.005, 0.005])
            base_r = rng.uniform(-0.03, 0.03, 3)
            t += 0.6  # slowly to the start pose, then hold
            waypoints.append({'time': t, 'position': base_p.tolist(),
                              'orientation': base_r.tolist()})
            t += rng.uniform(0.1, 0.2)
            waypoints.append({'time': t})
            sign = 1.0 if axis == 2 else rng.choice([-1.0, 1.0])
            out_p, out_r = base_p.copy(), base_r.copy()
            if axis < 3:
                out_p[axis] += sign * rng.uniform(0.012, 0.024)
            else:
                out_r[axis - 3] += sign * rng.uniform(0.12, 0.2)
            for position, rotation in ((out_p, out_r), (base_p, base_r)):
                t += move_s + rng.uniform(-spread_s, spread_s)
                waypoints.append({'time': t, 'position': position.tolist(),
                                  'orientation': rotation.tolist()})
                t += rng.uniform(0.05, 0.15)
                waypoints.append({'time': t})
    t += 0.6
    waypoints.append({'time': t, 'position': [0.0, 0.0, 0.0], 'orientation': [0.0, 0.0, 0.0]})
    waypoints.append({'time': t + 0.4})
    return {'intended_motion': {'reference': 'home', 'waypoints': waypoints}}


def run_script(script: dict, strategy: str, hand: str = 'firm', overrides: dict | None = None
               ) -> dict:
    """The report's metrics of one in-process session with this script and hand."""
    from dataclasses import replace

    import yaml

    from haptic_bringup import robustness
    from haptic_common.paths import package_file
    from haptic_driver.sim_device import SimConfig
    from haptic_tools import report
    from haptic_tools.free_space import AXES as FIT_AXES

    assert FIT_AXES == AXES
    FIT = _fit_params()
    hands = yaml.safe_load(package_file('haptic_model', 'config', 'hands.yaml').read_text())
    sim_config = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as f:
        yaml.safe_dump(script, f)
        path = f.name
    try:
        duration = float(script['intended_motion']['waypoints'][-1]['time'])
        run = robustness.Run(0, strategy, replace(sim_config, seed=11), path, SCENE, duration,
                             overrides, hand=robustness.hand_parameters(hands['hands'][hand]))
        series = robustness.closed_loop(run)
        res = report.analyse_series(series, report.Params(), strategy, SCENE, fp=FIT)
        return {**res['metrics'], 'null_reasons': res['null_reasons']}
    finally:
        Path(path).unlink()


def apparent(metrics: dict) -> list[float | None]:
    """Apparent mass x, y, z [kg] and inertia rx, ry, rz [kg m^2] (None: not identified)."""
    mass = metrics.get('apparent_mass') or {}
    inertia = metrics.get('apparent_inertia') or {}
    return [mass.get(a) for a in AXES[:3]] + [inertia.get(a) for a in AXES[3:]]


def apparent_upper(metrics: dict) -> list[float | None]:
    """The apparent mass (inertia) plus two standard errors of its fit, per DoF: what the
    acceptance compares (a fully compensated DoF has a value near zero and a large relative
    error)."""
    fits = metrics.get('apparent_fit') or {}
    out = []
    for axis, value in zip(AXES, apparent(metrics), strict=True):
        stderr = (fits.get(axis) or {}).get('mass_stderr')
        out.append(None if value is None or stderr is None else value + 2.0 * stderr)
    return out


def measure(seeds: int, hand: str = 'firm', strategies=STRATEGIES, overrides=None,
            first_seed: int = 1000) -> dict:
    out: dict[str, dict] = {}
    for strategy in strategies:
        rows = [run_script(held_out_script(first_seed + seed), strategy, hand, overrides)
                for seed in range(seeds)]
        for seed, m in enumerate(rows):
            print(f'  {strategy} script {first_seed + seed}: apparent {apparent(m)}, upper '
                  f'{apparent_upper(m)}, felt {m["free_space_felt_force_rms"]:.3f} N, nulls '
                  + '; '.join(f'{k}: {v}' for k, v in m['null_reasons'].items()
                              if k.startswith('apparent_mass') or
                              k.startswith('apparent_inertia')), flush=True)
        out[strategy] = {
            'apparent': [apparent(m) for m in rows],
            'apparent_upper': [apparent_upper(m) for m in rows],
            'felt_rms': [m['free_space_felt_force_rms'] for m in rows],
            'torque_rms': [m['free_space_felt_torque_rms'] for m in rows],
            'stable': [m['stable'] for m in rows],
        }
    return out


def _mean(values) -> float | None:
    """Mean over the scripts where the value was identified (None: in none)."""
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def ratios(results: dict, strategy: str) -> dict:
    """Per seed: apparent mass per DoF and felt force / torque RMS of ``strategy`` over open
    loop's on the same script."""
    ol, r = results['open_loop'], results[strategy]
    per_axis = [[None if a is None or b is None else a / b for a, b in zip(x, y, strict=True)]
                for x, y in zip(r['apparent'], ol['apparent'], strict=True)]
    return {'apparent': per_axis,
            'felt': [a / b for a, b in zip(r['felt_rms'], ol['felt_rms'], strict=True)],
            'torque': [a / b for a, b in zip(r['torque_rms'], ol['torque_rms'], strict=True)]}


def _cell(value: float | None, ratio: float | None, scale: float = 1.0) -> str:
    if value is None:
        return 'null'
    text = f'{value * scale:.3g}'
    return text if ratio is None or not math.isfinite(ratio) else f'{text} ({ratio:.0%})'


def table(results: dict) -> str:
    lines = ['| strategy | apparent mass x / y / z [kg] | apparent inertia rx / ry / rz '
             '[1e-3 kg m²] | felt force RMS [N] | felt torque RMS [N m] | stable |',
             '|---|---|---|---:|---:|---|']
    for strategy, r in results.items():
        q = ratios(results, strategy)
        mean = [_mean([row[i] for row in r['apparent']]) for i in range(6)]
        mean_ratio = [_mean([row[i] for row in q['apparent']]) for i in range(6)]
        trans = ' / '.join(_cell(mean[i], mean_ratio[i] if strategy != 'open_loop' else None)
                           for i in range(3))
        rot = ' / '.join(_cell(mean[i], mean_ratio[i] if strategy != 'open_loop' else None,
                               1e3) for i in range(3, 6))
        felt = _cell(_mean(r['felt_rms']), _mean(q['felt']) if strategy != 'open_loop' else None)
        torque = _cell(_mean(r['torque_rms']),
                       _mean(q['torque']) if strategy != 'open_loop' else None)
        lines.append(f'| {strategy} | {trans} | {rot} | {felt} | {torque} | '
                     f'{sum(r["stable"])}/{len(r["stable"])} |')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=3, help='held-out random scripts')
    parser.add_argument('--first-seed', type=int, default=1000,
                        help='seed of the first script (the next ones count up)')
    parser.add_argument('--hand', default='firm', help='hand of hands.yaml')
    parser.add_argument('--scale', type=float, default=None,
                        help='inertia compensation in every direction (default: as shipped)')
    args = parser.parse_args(argv)
    overrides = None if args.scale is None else {
        'inertia_compensation': args.scale, 'rotational_inertia_compensation': args.scale}
    results = measure(args.seeds, args.hand, overrides=overrides, first_seed=args.first_seed)
    print(f'Held-out fast free-space moves ({args.seeds} scripts, 0.3 +- 0.05 s per move), '
          f'{args.hand} hand, shipped plant, identified calibration; mean over the scripts '
          'where the DoF was identified, ratio to open loop per script then averaged:')
    print(table(results))
    q = ratios(results, 'computed_torque_pi')
    upper = [[None if u is None or o is None else u / o for u, o in zip(x, y, strict=True)]
             for x, y in zip(results['computed_torque_pi']['apparent_upper'],
                             results['open_loop']['apparent'], strict=True)]
    worst = [max((row[i] for row in upper if row[i] is not None), default=math.nan)
             for i in range(6)]
    print('computed_torque_pi, worst script per DoF (fit + 2 standard errors over open loop): '
          + ', '.join(f'{a} {w:.0%}' for a, w in zip(AXES, worst, strict=True))
          + f'; felt force {max(q["felt"]):.0%}, torque {max(q["torque"]):.0%}')
    return 0


def test_transparency_held_out_moves():
    """One held-out script: computed_torque_pi's apparent mass (inertia) <= 30 % of open loop's
    along every DoF and its felt force RMS <= 20 % (issue 11's acceptance; single scripts can
    exceed it along x, README)."""
    script = held_out_script(7)
    ol = run_script(script, 'open_loop')
    pi = run_script(script, 'computed_torque_pi')
    assert pi['stable'] and ol['stable']
    for a, b, axis in zip(apparent(pi), apparent(ol), AXES, strict=True):
        assert a is not None and b is not None, axis
        assert a <= 0.3 * b, (axis, a, b)
    assert pi['free_space_felt_force_rms'] <= 0.2 * ol['free_space_felt_force_rms']


if __name__ == '__main__':
    sys.exit(main())
