"""Robustness of the strategies: the session on N random plants around the nominal device.

    python -m haptic_bringup.robustness [--draws 20] [--seed 0] [--workers 2] [--out results]

Each draw is a simulated device of its own (haptic_driver.plant.draw_sim_config, ranges in
haptic_driver's config/robustness.yaml: masses, motor constants, amplifier gains, friction per
leg and direction, attachment points, current sensors), run through every strategy with
haptic_bringup's config/robustness_session.yaml (the session's protocol shortened: every DoF at
0.5 and 0.3 s per move, the wall push, the release) on the session's scene (wall). The
controller keeps the nominal device.yaml and control_node's declared defaults
(control_node_parameters.yaml), as the control node does. Its calibration
(``--calibration``): by default each drawn device first identifies itself
(haptic_driver.device_identification, what its user does before using it, ~35 s of device
time); ``shipped`` gives every draw haptic_control's config/calibration.yaml, identified on the
shipped plant (a batch of devices sharing one calibration); ``nominal`` the datasheet values.

The closed loop runs in-process, with the same ROS-free cores the nodes call -- the
controller core (haptic_control.controller), the simulated device (haptic_driver.sim_device)
and the virtual environment's scene and renderer (virtual_env) -- in the order of the lockstep
graph: sample k -> controller (reference rendered at the pose of sample k-1) -> command ->
the plant's next period. A process pool runs the (draw, strategy) runs on the cores. The
metrics are the report's (haptic_tools.report.analyse_series on the in-memory series, so
each metric has one definition) and ``stable`` is haptic_tools.run_stability's verdict.

Writes ``results/robustness.json``::

    {"draws": N, "strategies": {name: {"free_space_felt_force_rms": [..N],
     "contact_force_error_rms": [..N], "apparent_mass": [[x, y, z], ..N], "stable": [..N]}}}

plus ``robustness_details.json`` (plants, stability details, the ordering per draw),
``robustness.md`` and ``fig_robustness.png``.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
import json
import multiprocessing
import os
from pathlib import Path
import sys
import time

import numpy as np

STRATEGIES = ('open_loop', 'gravity_compensation', 'computed_torque', 'computed_torque_pi')
PAPER_CHAIN = ('open_loop', 'computed_torque', 'computed_torque_pi')
BASELINE_CHAIN = ('open_loop', 'gravity_compensation', 'computed_torque')
REQUIRED_KEYS = ('free_space_felt_force_rms', 'contact_force_error_rms', 'apparent_mass',
                 'stable')


USER_HAND = 'user.yaml'  # Run.hand's default: the session's hand (haptic_model's config)


@dataclass(frozen=True)
class Run:
    """One closed-loop run: which plant (draw), which strategy, what the user does."""

    draw: int
    strategy: str
    sim_config: object  # haptic_driver.sim_device.SimConfig (picklable, frozen)
    script: str  # intended-motion YAML
    scene: str  # virtual_env scene name or YAML
    duration_s: float
    controller: dict | None = None  # ControllerConfig overrides (None: control.yaml as is)
    calibration: object = None  # DeviceCalibration or calibration_file value; None: control.yaml
    # HandParameters, or None: nobody holds the tool; default: haptic_model's config/user.yaml.
    hand: object = USER_HAND
    initial_twist: tuple | None = None  # m/s, rad/s of the platform at the start (None: at rest)


def hand_parameters(entry):
    """HandParameters from a hands.yaml entry (a mapping, or None for the released hand)."""
    from haptic_model.user import HandParameters

    return None if entry is None else HandParameters.from_dict(entry)


def _config(package: str, name: str) -> Path:
    """``config/<name>`` shipped by ``package``."""
    from haptic_common.paths import package_file

    return package_file(package, 'config', name)


def controller_setup(strategy: str, device, overrides: dict | None = None, calibration=None):
    """(ControllerConfig, DeviceCalibration) as control_node builds them from its declared
    defaults (control_node_parameters.yaml), with ``strategy`` and any ``overrides`` of
    ControllerConfig fields; ``calibration`` (a DeviceCalibration or a calibration_file value)
    replaces the declared calibration_file."""
    from haptic_control.controller import CONTROL_NODE_PARAMETERS, ControllerConfig
    from haptic_model.calibration import DeviceCalibration

    config = ControllerConfig(**{**(overrides or {}), 'strategy': strategy})
    config.validate()
    if not isinstance(calibration, DeviceCalibration):
        name = (CONTROL_NODE_PARAMETERS['calibration_file'].default if calibration is None
                else calibration)
        calibration = DeviceCalibration.load(str(name), device)
    return config, calibration


def closed_loop(run: Run) -> dict:
    """Run the graph's cores in-process; returns the series the recorder would have stored
    (``{contract topic: bag_io.Series}``) for haptic_tools.report.analyse_series."""
    from scipy.spatial.transform import Rotation

    from haptic_common.rotations import matrix_from_quaternion
    from haptic_control.controller import Controller
    from haptic_driver.sim_device import SimulatedDevice
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.user import HandParameters, IntendedMotion
    from haptic_tools.bag_io import Series
    from virtual_env.renderer import Renderer
    from virtual_env.scene import resolve_scene

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    hand = (HandParameters.from_yaml(default_config_path(USER_HAND)) if run.hand == USER_HAND
            else run.hand)
    motion = None if hand is None else IntendedMotion.from_yaml(
        run.script, device.home_tcp_position, device.home_pose[:3, :3])
    sim = SimulatedDevice(device, run.sim_config, hand=hand, motion=motion)
    if run.initial_twist is not None:
        sim.reset(twist=np.asarray(run.initial_twist, dtype=float))
    ctrl = Controller(device, *controller_setup(run.strategy, device, run.controller,
                                                run.calibration))
    renderer = Renderer(resolve_scene(run.scene))
    n = int(round(run.duration_s * 1000.0))
    t = np.empty(n)
    rec = {key: np.empty((n, width)) for key, width in (
        ('servo_cf', 6), ('measured_cf', 6), ('measured_cp', 7), ('measured_cv', 6),
        ('felt', 6), ('true_position', 3), ('true_rotation', 9))}
    reference = np.zeros(6)
    sample = sim.step(np.zeros(6))
    for k in range(n):
        # Lockstep graph: the reference answering the previous pose, then the cycle.
        ctrl.set_reference(reference, sample.time_s)
        ctrl.step(sample.time_s, sample.positions_m, sample.currents_a)
        t[k] = sample.time_s
        rec['felt'][k] = sample.felt_wrench
        rec['true_position'][k] = sample.tcp_pose[:3, 3]
        rec['true_rotation'][k] = sample.tcp_pose[:3, :3].ravel()
        rec['measured_cp'][k] = ctrl.tcp_pose
        rec['measured_cv'][k] = ctrl.tcp_twist
        rec['measured_cf'][k] = ctrl.measured_wrench
        pose = ctrl.tcp_pose
        wrench = renderer.render(pose[:3], matrix_from_quaternion(*pose[3:].tolist()),
                                 ctrl.tcp_twist[:3])
        if wrench is not None:
            reference = wrench.copy()
        rec['servo_cf'][k] = reference
        sample = sim.step(ctrl.current_command)

    def series(topic, msgtype, fields):
        return Series(topic, msgtype, t, t, fields)

    wrench_type, pose_type = 'geometry_msgs/msg/WrenchStamped', 'geometry_msgs/msg/PoseStamped'
    quat = Rotation.from_matrix(rec['true_rotation'].reshape(n, 3, 3)).as_quat()
    return {
        'servo_cf': series('servo_cf', wrench_type, {'force': rec['servo_cf'][:, :3],
                                                     'torque': rec['servo_cf'][:, 3:]}),
        'measured_cf': series('measured_cf', wrench_type, {
            'force': rec['measured_cf'][:, :3], 'torque': rec['measured_cf'][:, 3:]}),
        'measured_cp': series('measured_cp', pose_type, {
            'position': rec['measured_cp'][:, :3], 'orientation': rec['measured_cp'][:, 3:]}),
        'measured_cv': series('measured_cv', 'geometry_msgs/msg/TwistStamped', {
            'linear': rec['measured_cv'][:, :3], 'angular': rec['measured_cv'][:, 3:]}),
        'sim/interaction_wrench': series('sim/interaction_wrench', wrench_type, {
            'force': rec['felt'][:, :3], 'torque': rec['felt'][:, 3:]}),
        'sim/true_pose': series('sim/true_pose', pose_type, {
            'position': rec['true_position'], 'orientation': quat}),
    }


def evaluate(run: Run) -> dict:
    """One run's metrics (the report's) and stability verdict; runs in a pool worker."""
    from haptic_tools import report

    started = time.perf_counter()
    series = closed_loop(run)
    res = report.analyse_series(series, report.Params(), run.strategy, run.scene)
    m = res['metrics']
    mass = m.get('apparent_mass') or {}
    return {
        'draw': run.draw, 'strategy': run.strategy,
        'free_space_felt_force_rms': m.get('free_space_felt_force_rms'),
        'contact_force_error_rms': m.get('contact_force_error_rms'),
        'apparent_mass': [mass.get(a) for a in ('x', 'y', 'z')],
        'stable': bool(m.get('stable')),
        'stability': res.get('stability'),
        'metrics': {k: v for k, v in m.items() if not isinstance(v, dict)},
        'null_reasons': res['null_reasons'],
        'wall_s': time.perf_counter() - started,
    }


CALIBRATIONS = ('identified', 'shipped', 'nominal')


def identify_device(sim_config):
    """The calibration a user gets by identifying this device (haptic_driver.
    device_identification: sensor zeros, amplifier gains, Kt/r, friction per leg and
    direction, from set-points, encoders and measured currents; ~35 s of device time)."""
    from haptic_driver import device_identification as di
    from haptic_model import DeviceModel, default_config_path

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    return di.identify(di.run_procedure(device, sim_config, seed=sim_config.seed), device
                       ).calibration


def draw_configs(draws: int, seed: int, ranges_path: Path | None = None) -> list:
    """``draws`` random SimConfigs (driver.yaml's settings with a random plant each)."""
    from haptic_driver.plant import PlantRanges, default_ranges_path, draw_sim_config
    from haptic_driver.sim_device import SimConfig

    base = SimConfig.from_yaml(_config('haptic_driver', 'driver.yaml'))
    ranges = PlantRanges.from_yaml(ranges_path or default_ranges_path())
    rng = np.random.default_rng(seed)
    return [draw_sim_config(rng, ranges, base) for _ in range(draws)]


def decreasing(values: dict, chain) -> bool | None:
    """Each strategy of ``chain`` strictly below the one before; None if a value is missing."""
    vals = [values.get(s) for s in chain]
    if any(v is None for v in vals):
        return None
    return all(b < a for a, b in zip(vals[:-1], vals[1:], strict=True))


def orderings(per_draw: list[dict[str, dict]]) -> dict:
    """Per draw: does the paper's ordering hold (transparency, contact error, both), does
    gravity_compensation sit between open_loop and computed_torque in free space?"""
    rows = []
    for draw in per_draw:
        free = {s: r['free_space_felt_force_rms'] for s, r in draw.items()}
        contact = {s: r['contact_force_error_rms'] for s, r in draw.items()}
        row = {'paper_free_space': decreasing(free, PAPER_CHAIN),
               'paper_contact': decreasing(contact, PAPER_CHAIN),
               'gravity_compensation_between': decreasing(free, BASELINE_CHAIN),
               'all_stable': all(r['stable'] for r in draw.values())}
        row['paper_both'] = (None if None in (row['paper_free_space'], row['paper_contact'])
                             else row['paper_free_space'] and row['paper_contact'])
        rows.append(row)
    counts = {key: sum(1 for r in rows if r[key]) for key in rows[0]} if rows else {}
    return {'per_draw': rows, 'counts': counts, 'draws': len(rows)}


def plot(results: dict, order: dict, out: Path) -> str:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(results['strategies'])
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    rng = np.random.default_rng(0)
    panels = (('free_space_felt_force_rms', 'free-space felt force RMS [N]', True),
              ('contact_force_error_rms', 'contact: felt - reference RMS [N]', True))
    for ax, (key, label, log) in zip(axes[:2], panels, strict=True):
        for j, n in enumerate(names):
            vals = np.array([np.nan if v is None else v for v in results['strategies'][n][key]])
            stable = np.array(results['strategies'][n]['stable'])
            x = j + rng.uniform(-0.15, 0.15, len(vals))
            ax.plot(x[stable], vals[stable], 'o', ms=4, color=f'C{j}')
            ax.plot(x[~stable], vals[~stable], 'x', ms=6, color='k')
        ax.set_xticks(range(len(names)), [n.replace('_', '\n') for n in names], fontsize=8)
        ax.set_ylabel(label)
        if log:
            ax.set_yscale('log')
        ax.grid(True, axis='y', alpha=0.3)
    ax = axes[2]
    width = 0.8 / len(names)
    for j, n in enumerate(names):
        masses = np.array([[np.nan if v is None else v for v in row]
                           for row in results['strategies'][n]['apparent_mass']], dtype=float)
        for i in range(3):
            col = masses[:, i]
            x = i + (j - (len(names) - 1) / 2) * width + rng.uniform(-0.03, 0.03, len(col))
            ax.plot(x, col, 'o', ms=3, color=f'C{j}', label=n if i == 0 else None)
    ax.set_xticks(range(3), ['x', 'y', 'z'])
    ax.set_ylabel('apparent mass [kg]')
    ax.legend(fontsize=7)
    ax.grid(True, axis='y', alpha=0.3)
    c = order['counts']
    fig.suptitle(f'{results["draws"]} random plants (x: unstable run). Paper ordering in '
                 f'{c.get("paper_both", 0)}/{results["draws"]} draws (free space '
                 f'{c.get("paper_free_space", 0)}, contact {c.get("paper_contact", 0)}); '
                 f'gravity compensation between open loop and computed torque in '
                 f'{c.get("gravity_compensation_between", 0)}', fontsize=9)
    fig.tight_layout()
    name = 'fig_robustness.png'
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def summary_markdown(results: dict, order: dict, details: dict) -> str:
    n = results['draws']
    c = order['counts']
    lines = ['# Robustness: the strategies on random plants', '',
             f'{n} plants drawn from `{details["ranges"]}` (seed {details["seed"]}), each '
             f'run through {", ".join(results["strategies"])} with `{details["script"]}` on '
             f'scene `{details["scene"]}` ({details["duration_s"]:g} s each), controller '
             f'calibration: {details["calibration"]}. Wall time {details["wall_s"]:.0f} s with '
             f'{details["workers"]} workers.', '',
             f"- the paper's ordering (open_loop > computed_torque > computed_torque_pi) holds "
             f'on the free-space felt force in {c.get("paper_free_space", 0)} of {n} draws, on '
             f'the contact force error in {c.get("paper_contact", 0)}, on both in '
             f'{c.get("paper_both", 0)};',
             f'- gravity_compensation lies between open_loop and computed_torque on the '
             f'free-space felt force in {c.get("gravity_compensation_between", 0)} of {n};',
             f'- every strategy stable in {c.get("all_stable", 0)} of {n} draws.', '',
             '| strategy | free-space felt force RMS [N] median (min-max) | contact error RMS '
             '[N] median (min-max) | apparent mass x / y / z [kg] median | stable |',
             '|---|---|---|---|---|']

    def stats(values):
        v = np.array([x for x in values if x is not None], dtype=float)
        if not v.size:
            return 'null'
        return f'{np.median(v):.3g} ({v.min():.3g}-{v.max():.3g})'

    for s, r in results['strategies'].items():
        masses = np.array([[np.nan if v is None else v for v in row]
                           for row in r['apparent_mass']], dtype=float)
        med = ' / '.join(f'{np.nanmedian(masses[:, i]):.3g}' if np.isfinite(masses[:, i]).any()
                         else 'null' for i in range(3))
        lines.append(f'| {s} | {stats(r["free_space_felt_force_rms"])} | '
                     f'{stats(r["contact_force_error_rms"])} | {med} | '
                     f'{sum(r["stable"])}/{n} |')
    lines += ['', '![robustness](fig_robustness.png)', '',
              '`stable` = bounded felt force and pose, no growing oscillation, device at rest '
              'after release (haptic_tools.run_stability). Unstable runs are marked with x in '
              'the figure.', '']
    unstable = [(r['draw'], r['strategy'], r['stability']) for r in details['runs']
                if not r['stable']]
    if unstable:
        lines += ['Unstable runs:', '']
        for d, s, st in unstable:
            lines.append(f'- draw {d}, {s}: bounded {st.get("bounded")}, growing oscillation '
                         f'{st.get("growing_oscillation")}, at rest {st.get("at_rest")} '
                         f'(max felt {st.get("max_felt_force")}, rest speed RMS '
                         f'{st.get("rest_speed_rms")})')
    return '\n'.join(lines) + '\n'


def run_study(draws: int, seed: int, workers: int, strategies: tuple[str, ...], script: Path,
              scene: str, duration_s: float | None, out: Path, ranges: Path | None = None,
              progress=None, calibration: str = 'identified') -> tuple[dict, dict]:
    """Draw the plants, run every (draw, strategy), write the results; returns (robustness
    results, details). ``calibration``: 'identified' (each drawn device identifies itself
    first, as its user would), 'shipped' (haptic_control's config/calibration.yaml,
    identified on the shipped plant, on every draw) or 'nominal' (device.yaml's datasheet
    values)."""
    if calibration not in CALIBRATIONS:
        raise ValueError(f'calibration must be one of {CALIBRATIONS}, got {calibration!r}')
    from haptic_common import yaml_text
    from haptic_driver.plant import default_ranges_path

    if progress is None:
        def progress(line):
            print(line, flush=True)
    if duration_s is None:
        data = yaml_text.safe_load(Path(script).read_text())
        duration_s = float(data['intended_motion']['waypoints'][-1]['time'])
    configs = draw_configs(draws, seed, ranges)
    started = time.monotonic()
    done: list[dict] = []
    context = multiprocessing.get_context('spawn')  # no fork after numba/MuJoCo start
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        if calibration == 'identified':
            calibrations = list(pool.map(identify_device, configs))
            progress(f'  identified {draws} devices ({time.monotonic() - started:.0f} s)')
        else:
            calibrations = [{'shipped': '', 'nominal': 'nominal'}[calibration]] * draws
        runs = [Run(i, s, cfg, str(script), scene, duration_s, None, calibrations[i])
                for i, cfg in enumerate(configs) for s in strategies]
        for result in pool.map(evaluate, runs):
            done.append(result)
            progress(f'  [{len(done):3d}/{len(runs)}] draw {result["draw"]:2d} '
                     f'{result["strategy"]:<20} free {_num(result["free_space_felt_force_rms"])}'
                     f' N, contact {_num(result["contact_force_error_rms"])} N, '
                     f'{"stable" if result["stable"] else "UNSTABLE"} '
                     f'({time.monotonic() - started:.0f} s)')
    results = {'draws': draws, 'strategies': {
        s: {key: [r[key] for r in done if r['strategy'] == s] for key in REQUIRED_KEYS}
        for s in strategies}}
    per_draw = [{r['strategy']: r for r in done if r['draw'] == i} for i in range(draws)]
    order = orderings(per_draw)
    details = {
        'draws': draws, 'seed': seed, 'script': str(script), 'scene': scene,
        'duration_s': duration_s, 'workers': workers, 'calibration': calibration,
        'ranges': str(ranges or default_ranges_path()),
        'wall_s': time.monotonic() - started, 'ordering': order,
        'plants': [_plain(asdict(cfg)) for cfg in configs],
        'runs': done,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / 'robustness.json').write_text(json.dumps(results, indent=2) + '\n')
    (out / 'robustness_details.json').write_text(json.dumps(_plain(details), indent=1) + '\n')
    plot(results, order, out)
    (out / 'robustness.md').write_text(summary_markdown(results, order, details))
    return results, details


def _num(v) -> str:
    return 'null' if v is None else f'{v:.3g}'


def _plain(value):
    """JSON-ready: tuples to lists, numpy scalars to floats."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--draws', type=int, default=20, help='number of random plants')
    parser.add_argument('--seed', type=int, default=0, help='seed of the plant draws')
    parser.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1),
                        help='processes (default: 2 or the number of cores)')
    parser.add_argument('--strategies', nargs='+', choices=STRATEGIES, default=list(STRATEGIES))
    parser.add_argument('--user-script', type=Path, default=None,
                        help="intended-motion YAML (default: haptic_bringup's "
                             'config/robustness_session.yaml)')
    parser.add_argument('--scene', default='wall', help='virtual_env scene name or YAML path')
    parser.add_argument('--duration', type=float, default=None,
                        help='device time per run [s] (default: the script length)')
    parser.add_argument('--ranges', type=Path, default=None,
                        help="plant ranges YAML (default: haptic_driver's config/robustness.yaml)")
    parser.add_argument('--calibration', choices=CALIBRATIONS, default='identified',
                        help="the controller's calibration per draw: identified on the drawn "
                             'device (default), the shipped calibration.yaml, or nominal')
    parser.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    args = parser.parse_args(argv)
    if args.draws < 1 or args.workers < 1:
        parser.error('--draws and --workers must be >= 1')
    script = (args.user_script or _config('haptic_bringup', 'robustness_session.yaml')).resolve()
    print(f'Robustness: {args.draws} plants x {len(args.strategies)} strategies, '
          f'{args.workers} workers, calibration {args.calibration}, script {script}')
    started = time.monotonic()
    results, details = run_study(args.draws, args.seed, args.workers, tuple(args.strategies),
                                 script, args.scene, args.duration, args.out.resolve(),
                                 args.ranges, calibration=args.calibration)
    c = details['ordering']['counts']
    print(f"paper's ordering on both free space and contact in {c.get('paper_both', 0)} of "
          f"{args.draws} draws; all stable in {c.get('all_stable', 0)}; "
          f'{time.monotonic() - started:.0f} s; results in {args.out}/robustness.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
