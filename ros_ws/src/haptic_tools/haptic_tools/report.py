"""Report from recorded bags: metrics.json, Figs 9-11 style plots and report.md (ROS-free).

    python -m haptic_tools.report --bags bags/ --out results/
    python -m haptic_tools.report --bag open_loop=bags/a --bag computed_torque_pi=bags/b

Strategy of a bag: `--bag STRATEGY=DIR`, else metadata.yaml custom_data `strategy` (written by
recorder_node's `strategy` parameter), else `strategy` in a sidecar DIR/session.yaml, else a
known strategy name contained in the directory name, else the directory name itself.

Signals (all at the TCP, base frame): reference Fe (servo_cf), device force from currents Fm
(measured_cf), felt wrench Fh (sim/interaction_wrench) and the true TCP pose (sim/true_pose),
the last two simulation ground truth. Contact metrics are computed on the servo_cf stamps.
Free space is decided from ground truth only (haptic_tools.free_space): the true TCP pose
against the scene's geometry (scene from the bag's session.yaml / metadata ``scene``, or
``--scene``), never from the controller's own pose estimate or the reference rendered from it.
Metric definitions: METRIC_DOCS below; :func:`analyse_series` is the one place they are
computed, for bags (:func:`analyse`) and for in-memory runs (haptic_bringup.robustness).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
import json
from pathlib import Path
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from haptic_tools import bag_io, run_stability  # noqa: E402
from haptic_tools import free_space as fs  # noqa: E402

STRATEGIES = ('open_loop', 'gravity_compensation', 'computed_torque', 'computed_torque_pi')
# The paper's ordering (sec. 5): each step better than the one before, lower is better.
PAPER_CHAIN = ('open_loop', 'computed_torque', 'computed_torque_pi')
# The baseline that isolates gravity: on free-space transparency it sits between open loop
# and computed torque.
BASELINE_CHAIN = ('open_loop', 'gravity_compensation', 'computed_torque')
FULL_CHAIN = STRATEGIES
# Strategies whose feed-forward carries the device's weight: their actuators produce G(X) at
# rest, which the device-side contact error must not count (see _static_feedforward).
GRAVITY_FEEDFORWARD = {'open_loop': False, 'gravity_compensation': True,
                       'computed_torque': True, 'computed_torque_pi': True}
# Lower is better for all of these; the paper's ordering is open_loop > ct > ct_pi.
ORDER_METRICS = ('free_space_felt_force_rms', 'contact_force_error_rms', 'contact_overshoot',
                 'settling_time')
FREE_SPACE_ORDER_METRICS = ('free_space_felt_force_rms', 'free_space_felt_torque_rms')
# Fm also carries the feed-forward (gravity, inertia, friction), so in free space it is not an
# error: free_space_device_force_rms is reported but not ranked.
DEVICE_ORDER_METRICS = ('device_contact_force_error_rms', 'device_contact_overshoot',
                        'device_settling_time')
METRIC_DOCS = {
    'free_space_felt_force_rms': (
        'N', 'RMS of |Fh| (felt force magnitude) over the samples of the free-space moves '
        '(transparency). Free space and moves from ground truth only: true TCP pose vs the '
        'scene, motion of the true TCP (haptic_tools.free_space).'),
    'free_space_felt_torque_rms': (
        'N m', 'RMS of |Fh torque| over the same samples.'),
    'felt_rms_by_speed': (
        'N, N m', 'Per speed class of the moves (equivalent minimum-jerk duration '
        '1.875 path / peak speed: under 0.4 s, 0.4-0.75 s, 0.75-1.5 s, over 1.5 s): moves, '
        'RMS |force|, RMS |torque|, and per DoF the RMS of that felt component over the '
        "class's moves along the DoF."),
    'apparent_mass': (
        'kg', 'Per translation x, y, z: m of the least-squares fit -F = m a + d v + '
        'c tanh(v/v_c) + K.pose + f0 of the felt force against the true TCP acceleration, '
        "velocity and pose over the free-space moves along that axis (open loop: the plant's "
        'own Cartesian mass; 0 = fully compensated).'),
    'apparent_damping': ('N s/m', 'd of the same fit, per translation.'),
    'apparent_inertia': (
        'kg m^2', 'Per rotation rx, ry, rz (about the TCP, base axes): the same fit of the felt '
        'torque against angular acceleration, rate and pose (plus the translational '
        'accelerations, coupled through the tool offset).'),
    'apparent_rotational_damping': ('N m s/rad', 'd of the rotational fits.'),
    'apparent_fit': (
        '-', 'Per DoF: samples, mass/inertia with its standard error, damping, Coulomb term, '
        'R^2, inertial share (RMS(m a) / RMS of the felt variation) of the fit.'),
    'free_space_moves': ('-', 'Free-space moves found in the true motion.'),
    'contact_force_error_rms': (
        'N', 'RMS of |Fh - Fe| over the steady part (last steady_fraction) of every '
        'contact episode.'),
    'contact_force_bias': (
        'N', 'Mean over contact episodes of (Fh - Fe).n over the steady part: the static error '
        '(n = unit direction of the mean Fe of the episode).'),
    'contact_overshoot': (
        'ratio', 'Mean over contact episodes of max(0, (max Fh.n - F_h,ss) / F_h,ss), '
        'F_h,ss = mean Fh.n over the steady part: relative to the steady felt force, so a '
        'bias (contact_force_bias) is not an overshoot.'),
    'settling_time': (
        's', 'Mean over contact episodes of the time from contact onset until Fh.n stays '
        'within +-settle_band*F_h,ss of F_h,ss to the end of the episode (null if it never '
        'does).'),
    'free_space_device_force_rms': (
        'N', 'RMS of |Fm - mean Fm| over the free-space move samples: how much the actuator '
        'wrench varies in free space (the compensation at work, not an error; not ranked).'),
    'device_contact_force_error_rms': (
        'N', 'As contact_force_error_rms with Fm - B for Fh: B = the static actuator wrench '
        'the strategy commands at the measured pose, G(X) of the nominal simplified model for '
        'strategies with gravity feed-forward, 0 for open loop. B depends on the pose only, so '
        'it does not change when the tool stops (friction and inertia feed-forward vanish at '
        'rest; a baseline measured while moving would keep them).'),
    'device_contact_force_bias': ('N', 'As contact_force_bias with Fm - B for Fh.'),
    'device_contact_overshoot': ('ratio', 'As contact_overshoot with Fm - B for Fh.'),
    'device_settling_time': ('s', 'As settling_time with Fm - B for Fh.'),
    'device_force_tracking_rms': ('N', 'RMS of |Fm - Fe| over all samples.'),
    'contact_reference_force': ('N', 'Mean steady reference F_ss over contact episodes.'),
    'contact_episodes': ('-', 'Contact episodes: |Fe| > contact_force_threshold for at least '
                         'min_contact_s (gaps < 50 ms merged), while the hand holds the tool '
                         '(Fh not exactly zero; where there is no ground truth, Fe alone).'),
    'free_space_samples': ('-', 'Samples in free space (ground truth: burr clearance > '
                           'contact_margin, no rendered contact at the true pose, not within '
                           'contact_guard of a contact, tool held: Fh not exactly zero).'),
    'tcp_speed_rms': ('m/s', 'RMS true TCP speed (|v| + 0.1 m |w|) over the session '
                      '(measured_cv where there is no ground truth).'),
    'duration': ('s', 'Span of the servo_cf stamps.'),
    'recorder_drops': ('-', 'Messages the recorder counted as dropped (null: not recorded '
                       'by recorder_node).'),
    'stable': ('bool', 'Bounded felt force (<= 100 N) and pose (<= 50 mm from the start), no '
               'growing oscillation of the felt force above 10 Hz (to > 3 N), device at rest '
               '(RMS speed < 5 mm/s over the last 0.5 s) after the hand lets go '
               '(haptic_tools.run_stability; ground truth).'),
}
NESTED_METRICS = ('felt_rms_by_speed', 'apparent_mass', 'apparent_damping', 'apparent_inertia',
                  'apparent_rotational_damping', 'apparent_fit')

FELT = 'sim/interaction_wrench'
NO_FELT = ('no sim/interaction_wrench in the bag (real device: the force the hand feels is '
           'not measured; felt force and transparency need the simulation ground truth)')


@dataclass
class Params:
    contact_force_threshold: float = 1.0  # N, |Fe| above: contact
    min_contact_s: float = 0.2
    steady_fraction: float = 0.5
    settle_band: float = 0.05


def strategy_from_name(path: Path) -> str | None:
    name = path.name.lower()
    for s in sorted(STRATEGIES, key=len, reverse=True):
        if s in name:
            return s
    return None


def bag_strategy(path: Path) -> str:
    info = bag_io.session_info(path)
    return info.get('strategy') or strategy_from_name(path) or path.name


def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x)))


def _interp(t_grid, t, values):
    order = np.argsort(t, kind='stable')
    t, values = t[order], values[order]
    return np.column_stack([np.interp(t_grid, t, values[:, i]) for i in range(values.shape[1])])


def episodes(t, active, min_dur, merge_gap=0.05) -> list[tuple[int, int]]:
    """[i0, i1) index ranges where `active`, gaps < merge_gap merged, duration >= min_dur."""
    idx = np.flatnonzero(np.diff(np.concatenate([[0], active.astype(int), [0]])))
    runs = [[a, b] for a, b in zip(idx[::2], idx[1::2], strict=True)]
    merged: list[list[int]] = []
    for a, b in runs:
        if merged and t[a] - t[merged[-1][1] - 1] < merge_gap:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged if t[b - 1] - t[a] >= min_dur]


def step_response(t, y, f_ss, band) -> tuple[float, float | None]:
    """(overshoot ratio, settling time from t[0] or None) of y towards f_ss."""
    over = max(0.0, float((np.max(y) - f_ss) / f_ss))
    outside = np.flatnonzero(np.abs(y - f_ss) > band * abs(f_ss))
    if len(outside) == 0:
        return over, 0.0
    last = outside[-1]
    if last >= len(y) - 1:
        return over, None
    return over, float(t[last + 1] - t[0])


def _contact_metrics(t, fe, f, eps, p: Params, prefix: str, out: dict, why: dict) -> None:
    err_sq, biases, overs, settles, unsettled, no_push = [], [], [], [], 0, 0
    for a, b in eps:
        n = fe[a:b].mean(axis=0)
        n /= np.linalg.norm(n)
        ts = t[a] + (1.0 - p.steady_fraction) * (t[b - 1] - t[a])
        steady = slice(a + int(np.searchsorted(t[a:b], ts)), b)
        f_ref = float(np.mean(fe[steady] @ n))
        f_own = float(np.mean(f[steady] @ n))
        err_sq.append(np.sum((f[steady] - fe[steady]) ** 2, axis=1))
        biases.append(f_own - f_ref)
        if f_own <= 0.05 * f_ref:  # the force does not push back along the reference
            no_push += 1
            continue
        # Overshoot and settling towards the force's own steady value: a bias is not an
        # overshoot (it is contact_force_bias).
        over, settle = step_response(t[a:b], f[a:b] @ n, f_own, p.settle_band)
        overs.append(over)
        if settle is None:
            unsettled += 1
        else:
            settles.append(settle)
    names = ('contact_force_error_rms', 'contact_force_bias', 'contact_overshoot',
             'settling_time')
    keys = [k if not prefix else f'{prefix}_{k}' for k in names]
    out[keys[0]] = float(np.sqrt(np.mean(np.concatenate(err_sq))))
    out[keys[1]] = float(np.mean(biases))
    out[keys[2]] = float(np.mean(overs)) if overs else None
    out[keys[3]] = float(np.mean(settles)) if settles else None
    if no_push:
        text = (f'in {no_push} of {len(eps)} contact episodes the steady force along the '
                'reference is below 5 % of it (no step response to measure)')
        why[keys[2]] = text
        if not settles:
            why[keys[3]] = text
    if unsettled:
        why[keys[3]] = (f'{unsettled} of {len(eps)} contact episodes never stayed within '
                        f'+-{100 * p.settle_band:.0f}% of their steady force'
                        + (' (mean over the settled ones)' if settles else ''))


def _measured_speed(series: dict, t_grid) -> np.ndarray | None:
    cv = series.get('measured_cv')
    if cv is not None and cv.fields['linear'].shape[1] == 3:
        v = (np.linalg.norm(cv.fields['linear'], axis=1)
             + fs.ROTATION_LENGTH_M * np.linalg.norm(cv.fields['angular'], axis=1))
        return np.interp(t_grid, cv.t, v)
    return None


def _platform_pose(device, position, quaternion) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    pose[:3, 3] = position - pose[:3, :3] @ device.tcp_offset
    return pose


def _static_feedforward(strategy: str, t, eps, series: dict, device=None
                        ) -> tuple[np.ndarray | None, str]:
    """B (n, 6): the static actuator wrench at the TCP the strategy commands at the measured
    pose, on the contact-episode samples (zero elsewhere); or None and why not.

    G(X) of the nominal simplified model (eq. 15, what the controller's feed-forward holds)
    for strategies with gravity feed-forward, zero for open loop. It depends on the pose only:
    friction and inertia feed-forward, which vanish when the tool stops, are not in it.
    """
    if strategy not in GRAVITY_FEEDFORWARD:
        return None, (f'strategy {strategy!r} unknown: its static feed-forward (the baseline '
                      'of the device-side contact metrics) is not known')
    out = np.zeros((len(t), 6))
    if not GRAVITY_FEEDFORWARD[strategy] or not eps:
        return out, ''
    cp = series.get('measured_cp')
    if cp is None or cp.fields['orientation'].shape[1] != 4:
        return None, 'no measured_cp: the gravity feed-forward at the pose cannot be computed'
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.dynamics import cartesian_force

    device = device or DeviceModel.from_yaml(default_config_path('device.yaml'))
    idx = np.clip(np.searchsorted(cp.t, t), 0, len(cp.t) - 1)
    zero = np.zeros(6)
    for a, b in eps:
        for k in range(a, b):
            j = idx[k]
            pose = _platform_pose(device, cp.fields['position'][j], cp.fields['orientation'][j])
            f = cartesian_force(device, pose, zero, zero, model='simplified')
            offset = pose[:3, :3] @ device.tcp_offset
            out[k, :3] = f[:3]
            out[k, 3:] = f[3:] - np.cross(offset, f[:3])  # torque about the TCP
    return out, ''


def _unique_stamps(s: bag_io.Series) -> bag_io.Series:
    """The series sorted by stamp, each stamp once (its first message)."""
    order = np.argsort(s.t, kind='stable')
    t = s.t[order]
    keep = np.r_[True, np.diff(t) > 0.0]
    idx = order[keep]
    return bag_io.Series(s.topic, s.msgtype, s.t[idx], s.t_bag[idx],
                         {k: v[idx] for k, v in s.fields.items()})


def _free_space(series: dict, scene, fp: fs.FreeSpaceParams, m: dict, why: dict) -> dict:
    """Ground-truth free-space metrics into ``m``; returns the signals for figures/masks."""
    keys = ('free_space_felt_force_rms', 'free_space_felt_torque_rms', 'felt_rms_by_speed',
            'free_space_moves', 'free_space_samples', 'apparent_mass', 'apparent_damping',
            'apparent_inertia', 'apparent_rotational_damping', 'apparent_fit')

    def null_all(reason):
        for k in keys:
            if m.get(k) is None:
                why.setdefault(k, reason)

    felt_s, pose_s = series.get(FELT), series.get('sim/true_pose')
    if felt_s is None:
        null_all(NO_FELT)
        return {}
    if pose_s is None or pose_s.fields['orientation'].shape[1] != 4:
        null_all('no sim/true_pose in the bag: free space and the TCP motion need the true pose')
        return {}
    if scene is None:
        null_all("scene unknown (no `scene` in the bag's session.yaml or metadata, no "
                 '--scene): free space cannot be told from ground truth without its geometry')
        return {}
    # A lockstep driver re-publishes a step nobody answered yet: the same stamp again.
    felt_s, pose_s = _unique_stamps(felt_s), _unique_stamps(pose_s)
    t = felt_s.t
    felt = np.column_stack([felt_s.fields['force'], felt_s.fields['torque']])
    kin = fs.resample(fs.tcp_kinematics(pose_s.t, pose_s.fields['position'],
                                        pose_s.fields['orientation']), t)
    pos = _interp(t, pose_s.t, pose_s.fields['position'])
    quat = pose_s.fields['orientation'][np.clip(np.searchsorted(pose_s.t, t), 0,
                                                len(pose_s.t) - 1)]
    contact = fs.scene_contact(pos, quat, scene, fp.contact_margin)
    held = np.any(felt != 0.0, axis=1)  # a released hand feels exactly nothing
    free = ~fs.dilate(contact, t, fp.contact_guard) & held & kin.valid
    m['free_space_samples'] = int(free.sum())
    speed = kin.speed()
    if np.isfinite(speed).any():
        m['tcp_speed_rms'] = _rms(speed[np.isfinite(speed)])
    moves = fs.find_moves(kin, free, fp)
    m['free_space_moves'] = len(moves)
    sig = {'t': t, 'felt': felt, 'position': pos, 'quaternion': quat, 'free': free,
           'contact': contact, 'moves': moves}
    if not moves:
        null_all(f'no free-space move in the true motion (speed above {fp.moving_speed} m/s '
                 f'peaking above {fp.min_peak_speed} m/s, away from the scene, tool held)')
        return sig
    in_moves = fs.move_mask(len(t), moves)
    m['free_space_felt_force_rms'] = _rms(np.linalg.norm(felt[in_moves, :3], axis=1))
    m['free_space_felt_torque_rms'] = _rms(np.linalg.norm(felt[in_moves, 3:], axis=1))
    m['felt_rms_by_speed'] = fs.felt_by_speed(felt, moves)
    fits = fs.fit_apparent_dynamics(kin, felt, moves, fp)
    apparent, apparent_why = fs.apparent_metrics(fits)
    m.update(apparent)
    why.update(apparent_why)
    return sig


def analyse_series(series: dict, p: Params, strategy: str, scene=None,
                   fp: fs.FreeSpaceParams | None = None, device=None) -> dict:
    """Metrics, null reasons and signals of one session given as ``{contract topic name:
    bag_io.Series}`` (from a bag or from memory). ``scene``: a virtual_env Scene, a scene
    name/path, or None (then the free-space metrics are null)."""
    fp = fp or fs.FreeSpaceParams()
    m: dict = dict.fromkeys(METRIC_DOCS)
    why: dict[str, str] = {}
    res = {'bag': None, 'topics': {b: len(s) for b, s in series.items()}, 'metrics': m,
           'null_reasons': why, 'signals': {}, 'moves': []}
    truth = _free_space(series, scene, fp, m, why)
    res['moves'] = [mv.summary() for mv in truth.get('moves', [])]
    if truth:
        res['stability'] = run_stability.assess(truth['t'], truth['felt'], truth['position'],
                                            truth['quaternion'])
        m['stable'] = res['stability']['stable']
    else:
        why['stable'] = why.get('free_space_felt_force_rms', NO_FELT)
    if 'servo_cf' not in series:
        for k in METRIC_DOCS:
            if m.get(k) is None:
                why.setdefault(k, 'no servo_cf (reference force) in the bag')
        return res
    ref = series['servo_cf']
    order = np.argsort(ref.t, kind='stable')
    t = ref.t[order]
    fe = ref.fields['force'][order]
    t0 = float(t[0])
    m['duration'] = float(t[-1] - t[0])
    fm = _interp(t, series['measured_cf'].t, series['measured_cf'].fields['force']) \
        if 'measured_cf' in series else None
    fh = _interp(t, series[FELT].t, series[FELT].fields['force']) if FELT in series else None
    res['signals'] = {'t': t - t0, 'fe': fe, 'fm': fm, 'fh': fh}
    if truth:
        res['signals']['truth'] = {**truth, 't': truth['t'] - t0,
                                   'moves': [(mv.start - t0, mv.start - t0 + mv.span)
                                             for mv in truth['moves']]}
    if m['tcp_speed_rms'] is None:
        speed = _measured_speed(series, t)
        if speed is not None:
            m['tcp_speed_rms'] = _rms(speed)
        else:
            why['tcp_speed_rms'] = 'no sim/true_pose or measured_cv in the bag'

    fe_mag = np.linalg.norm(fe, axis=1)
    active = fe_mag > p.contact_force_threshold
    if fh is not None:
        # Only while the hand holds the tool: after it lets go it feels exactly nothing, and
        # the tool resting on the wall is not the contact the user experiences.
        felt_s = _unique_stamps(series[FELT])
        held = np.hypot.reduce(np.column_stack([felt_s.fields['force'],
                                                felt_s.fields['torque']]), axis=1) > 0.0
        active &= np.interp(t, felt_s.t, held.astype(float)) > 0.5
    eps = episodes(t, active, p.min_contact_s)
    m['contact_episodes'] = len(eps)
    res['signals']['episodes'] = [(float(t[a] - t0), float(t[b - 1] - t0)) for a, b in eps]
    why_contact = (f'no contact episode (|Fe| > {p.contact_force_threshold} N for '
                   f'>= {p.min_contact_s} s)')
    if eps:
        m['contact_reference_force'] = float(np.mean(
            [np.linalg.norm(fe[a:b].mean(axis=0)) for a, b in eps]))
    else:
        why['contact_reference_force'] = why_contact

    # Felt force in contact.
    felt_keys = ('contact_force_error_rms', 'contact_force_bias', 'contact_overshoot',
                 'settling_time')
    if fh is None:
        for k in felt_keys:
            why[k] = NO_FELT
    elif eps:
        _contact_metrics(t, fe, fh, eps, p, '', m, why)
    else:
        for k in felt_keys:
            why[k] = why_contact
    # Device side: Fm minus the static feed-forward, and its variation in free space.
    device_keys = tuple(f'device_{k}' for k in felt_keys)
    if fm is None:
        for k in device_keys + ('free_space_device_force_rms', 'device_force_tracking_rms'):
            why[k] = 'no measured_cf in the bag'
        return res
    m['device_force_tracking_rms'] = _rms(np.linalg.norm(fm - fe, axis=1))
    if truth and truth['moves']:
        moving = fs.move_mask(len(truth['t']), truth['moves'])
        on_grid = np.interp(t, truth['t'] + t0, moving.astype(float)) > 0.5
        if on_grid.any():
            fm_free = fm[on_grid]
            m['free_space_device_force_rms'] = _rms(np.linalg.norm(
                fm_free - fm_free.mean(axis=0), axis=1))
    if m['free_space_device_force_rms'] is None:
        why['free_space_device_force_rms'] = why.get(
            'free_space_felt_force_rms', 'no free-space move samples on the servo_cf stamps')
    if not eps:
        for k in device_keys:
            why[k] = why_contact
        return res
    baseline, why_baseline = _static_feedforward(strategy, t, eps, series, device)
    if baseline is None:
        for k in device_keys:
            why[k] = why_baseline
        return res
    fm_rel = fm - baseline[:, :3]
    res['signals']['fm_rel'] = fm_rel
    _contact_metrics(t, fe, fm_rel, eps, p, 'device', m, why)
    return res


def analyse(path: Path, p: Params, scene: str | None = None, strategy: str | None = None
            ) -> dict:
    """Metrics, null reasons and signals of one bag (see :func:`analyse_series`)."""
    meta = bag_io.read_metadata(path)
    names = [x['topic_metadata']['name'] for x in meta['topics_with_message_count']]
    resolved = {base: bag_io.match_topic(names, base) for base in bag_io.DEFAULT_TOPICS}
    raw = bag_io.load_series(path, [r for r in resolved.values() if r])
    series = {base: raw[r] for base, r in resolved.items() if r in raw and len(raw[r])}
    info = bag_io.session_info(path)
    strategy = strategy or bag_strategy(path)
    res = analyse_series(series, p, strategy, scene or info.get('scene') or None)
    res['bag'] = str(path)
    rec = info.get('recorder_summary')
    if rec:
        res['metrics']['recorder_drops'] = json.loads(rec).get('drops_total')
    else:
        res['null_reasons']['recorder_drops'] = ('bag not written by recorder_node (no drop '
                                                 'accounting)')
    res['scene'] = scene or info.get('scene')
    return res


# --- text -----------------------------------------------------------------------------------

def _fmt(v) -> str:
    if v is None:
        return 'null'
    if isinstance(v, int):
        return str(v)
    return f'{v:.4g}'


def ordering(results: dict[str, dict], keys=ORDER_METRICS, chain=PAPER_CHAIN
             ) -> tuple[list[str], dict]:
    """Per metric: is each strategy of ``chain`` better (lower) than the one before it?"""
    lines, verdict = [], {}
    for k in keys:
        vals = {s: results[s]['metrics'].get(k) if s in results else None for s in chain}
        if any(v is None for v in vals.values()):
            miss = [s for s, v in vals.items() if v is None]
            lines.append(f'- `{k}`: not decidable (null or missing for {", ".join(miss)}).')
            continue
        nums = ', '.join(f'{s} {_fmt(v)}' for s, v in vals.items())
        fails = [f'{b} is not better than {a}' for a, b in zip(chain[:-1], chain[1:], strict=True)
                 if not vals[b] < vals[a]]
        verdict[k] = not fails
        lines.append(f'- `{k}` [{METRIC_DOCS[k][0]}]: {nums} — '
                     + ('ordering holds.' if not fails else 'does not hold: '
                        + '; '.join(fails) + '.'))
    return lines, verdict


def apparent_table(results: dict[str, dict]) -> list[str]:
    """Markdown: apparent mass/inertia and damping per DoF and strategy, and the ratio of
    computed_torque_pi to open_loop."""
    names = list(results)
    rows = ['| DoF | quantity | ' + ' | '.join(names) + ' | computed_torque_pi / open_loop |',
            '|---|---|' + '---|' * (len(names) + 1)]
    for ax in fs.AXES:
        rot = ax in fs.ROTATIONS
        for key, unit in ((('apparent_inertia', 'kg m^2'), ('apparent_rotational_damping',
                                                            'N m s/rad')) if rot else
                          (('apparent_mass', 'kg'), ('apparent_damping', 'N s/m'))):
            vals = {n: (results[n]['metrics'].get(key) or {}).get(ax) for n in names}
            cells = []
            for n in names:
                v = vals[n]
                fit = (results[n]['metrics'].get('apparent_fit') or {}).get(ax) or {}
                if v is not None and key in ('apparent_mass', 'apparent_inertia'):
                    cells.append(f'{_fmt(v)} ± {_fmt(fit.get("mass_stderr"))} '
                                 f'(R² {_fmt(fit.get("r2"))})')
                else:
                    cells.append(_fmt(v))
            ol, pi = vals.get('open_loop'), vals.get('computed_torque_pi')
            ratio = _fmt(pi / ol) if ol not in (None, 0.0) and pi is not None else 'n/a'
            rows.append(f'| {ax} | {key.replace("apparent_", "")} [{unit}] | '
                        + ' | '.join(cells) + f' | {ratio} |')
    return rows


def speed_table(results: dict[str, dict]) -> list[str]:
    """Markdown: felt force/torque RMS per speed class of the moves and strategy."""
    names = list(results)
    rows = ['| moves | felt | ' + ' | '.join(names) + ' |', '|---|---|' + '---|' * len(names)]
    for label in fs.SPEED_CLASSES:
        per = {n: (results[n]['metrics'].get('felt_rms_by_speed') or {}).get(label)
               for n in names}
        if not any(per.values()):
            continue
        count = '/'.join(str(v['moves']) if v else '0' for v in per.values())
        rows.append(f'| {label} ({count}) | force [N] | '
                    + ' | '.join(_fmt(v['force']) if v else 'null' for v in per.values())
                    + ' |')
        rows.append(f'| {label} | torque [N m] | '
                    + ' | '.join(_fmt(v['torque']) if v else 'null' for v in per.values())
                    + ' |')
        for ax in fs.AXES:
            unit = 'N m' if ax in fs.ROTATIONS else 'N'
            rows.append(f'| {label} | along {ax} [{unit}] | '
                        + ' | '.join(_fmt(v['axis'].get(ax)) if v else 'null'
                                     for v in per.values()) + ' |')
    return rows


def _change(a: float, b: float) -> str:
    if a == 0:
        return 'n/a'
    return f'{100.0 * (b - a) / abs(a):+.0f}%'


def discussion(results: dict[str, dict], verdict: dict, dverdict: dict) -> list[str]:
    """Explanations generated from the numbers."""
    out = []
    g = {s: results[s]['metrics'] for s in STRATEGIES if s in results}
    if not all(s in g for s in STRATEGIES):
        missing = [s for s in STRATEGIES if s not in g]
        out.append(f'Bags for {", ".join(missing)} are missing, so the comparison of the '
                   'four strategies can only be made partially.')
    felt_known = [k for k in ORDER_METRICS if k in verdict]
    if felt_known:
        held = [k for k in felt_known if verdict[k]]
        out.append(f"On the force the simulated hand feels, the paper's ordering holds for "
                   f'{len(held)} of {len(felt_known)} decidable metrics'
                   + (f' ({", ".join(held)})' if held else '') + '.')
    dev_known = [k for k in DEVICE_ORDER_METRICS if k in dverdict]
    if dev_known:
        held = [k for k in dev_known if dverdict[k]]
        out.append(f"On the device force computed from motor currents (what the paper's Figs "
                   f'9-11 show), it holds for {len(held)} of {len(dev_known)} decidable '
                   'metrics.')

    def pair(k, a, b):
        if a in g and b in g and g[a].get(k) is not None and g[b].get(k) is not None:
            return g[a][k], g[b][k]
        return None

    fg = pair('free_space_felt_force_rms', 'open_loop', 'gravity_compensation')
    if fg:
        out.append(f'Gravity compensation alone takes the free-space felt force from '
                   f'{_fmt(fg[0])} N to {_fmt(fg[1])} N ({_change(*fg)}): in open loop most '
                   'of what the hand feels is the weight of the mechanism.')
    ff = pair('free_space_felt_force_rms', 'gravity_compensation', 'computed_torque') or \
        pair('free_space_felt_force_rms', 'open_loop', 'computed_torque')
    if ff:
        base = 'gravity compensation' if 'gravity_compensation' in g else 'open loop'
        if ff[1] < ff[0]:
            out.append(f'The rest of eq. (15) -- friction, back-EMF and the (scaled) inertia '
                       f'feed-forward -- lowers it from {_fmt(ff[0])} N ({base}) to '
                       f'{_fmt(ff[1])} N with computed torque ({_change(*ff)}).')
        else:
            out.append(f'Computed torque does not lower the free-space felt force below {base} '
                       f'({_fmt(ff[0])} N vs {_fmt(ff[1])} N): its friction and inertia terms '
                       'do not match the simulated device well enough, or the estimates they '
                       'use add noise.')
    masses = {s: g[s].get('apparent_mass') or {} for s in g}
    ol_m, pi_m = masses.get('open_loop', {}), masses.get('computed_torque_pi', {})
    known = [ax for ax in fs.TRANSLATIONS if ol_m.get(ax) and pi_m.get(ax) is not None]
    if known:
        ratios = ', '.join(f'{ax} {_fmt(pi_m[ax])} vs {_fmt(ol_m[ax])} kg '
                           f'({_change(ol_m[ax], pi_m[ax])})' for ax in known)
        kept = min(pi_m[ax] / ol_m[ax] for ax in known)
        if kept > 0.5:
            verdict_text = ('most of the mass remains: the inertia feed-forward ships scaled '
                            'down (control.yaml inertia_compensation) and acts on a lagged '
                            'acceleration estimate, so full inertia compensation is not '
                            'achieved.')
        elif kept > 0.1:
            verdict_text = 'a substantial part of the mass is compensated.'
        else:
            verdict_text = 'the device feels nearly massless along these axes.'
        out.append(f'Apparent mass the hand feels in free space, computed_torque_pi vs '
                   f'open_loop: {ratios}. Open loop adds no force of its own, so it feels the '
                   f"plant's own Cartesian mass; with computed torque and PI {verdict_text}")
    missing_axes = [ax for ax in fs.TRANSLATIONS if ol_m.get(ax) is None]
    if g and missing_axes:
        out.append(f'Apparent mass along {", ".join(missing_axes)} is null in open loop: see '
                   'the null reasons (not excited by the moves of this session).')
    fp = pair('free_space_felt_force_rms', 'computed_torque', 'computed_torque_pi')
    if fp:
        rel = abs(fp[1] - fp[0]) / max(abs(fp[0]), 1e-12)
        if rel < 0.05:
            out.append(f'PI force feedback changes the free-space felt force little '
                       f'({_fmt(fp[0])} N -> {_fmt(fp[1])} N): the loop closes on the force '
                       'computed from motor currents, which in free space is already close to '
                       'the zero reference; inertia and friction of the mechanism downstream '
                       'of the motor currents are outside that loop.')
        elif fp[1] < fp[0]:
            out.append(f'PI force feedback lowers the free-space felt force further '
                       f'({_fmt(fp[0])} N -> {_fmt(fp[1])} N, {_change(*fp)}).')
        else:
            out.append(f'PI force feedback raises the free-space felt force '
                       f'({_fmt(fp[0])} N -> {_fmt(fp[1])} N, {_change(*fp)}): the loop drives '
                       'the current-derived force to the reference, which can fight the '
                       'feed-forward and make the device feel heavier or noisier.')
    ce = pair('contact_force_error_rms', 'computed_torque', 'computed_torque_pi')
    de = pair('device_contact_force_error_rms', 'computed_torque', 'computed_torque_pi')
    if ce and de:
        if de[1] < de[0] and not ce[1] < ce[0]:
            out.append(f'In contact, PI feedback reduces the device-side error (measured_cf vs '
                       f'servo_cf: {_fmt(de[0])} N -> {_fmt(de[1])} N) but not the felt error '
                       f'({_fmt(ce[0])} N -> {_fmt(ce[1])} N): the felt force differs from the '
                       'current-derived force by the device dynamics and friction the current '
                       'loop cannot observe.')
        elif de[1] < de[0] and ce[1] < ce[0]:
            out.append(f'In contact, PI feedback reduces both the device-side error '
                       f'({_fmt(de[0])} N -> {_fmt(de[1])} N) and the felt error '
                       f"({_fmt(ce[0])} N -> {_fmt(ce[1])} N), as in the paper's Fig. 11.")
    ov = pair('contact_overshoot', 'open_loop', 'computed_torque')
    if ov and ov[1] > 0.0:
        out.append(f'With computed torque the felt contact force still overshoots by '
                   f'{100 * ov[1]:.0f}% (open loop {100 * ov[0]:.0f}%); the paper reports '
                   'remaining error and overshoot for this strategy too (Fig. 10).')
    nulls = sorted({k for s in g for k, v in g[s].items() if v is None
                    and k in ORDER_METRICS + DEVICE_ORDER_METRICS + FREE_SPACE_ORDER_METRICS})
    if nulls:
        out.append('Metrics that are null are listed with their reason above; they do not '
                   'count for or against the ordering.')
    out.append('Differences from the paper are expected in kind: the paper shows the reference '
               'force and the force computed from motor currents on the real device with a '
               'human user, whereas these numbers come from the recorded sessions analysed '
               'here (a simulated device and user model where the bags contain '
               'sim/interaction_wrench), so absolute values are not comparable, only the '
               'ordering.')
    return out


# --- plots ----------------------------------------------------------------------------------

def plot_strategy(name: str, res: dict, out: Path) -> str | None:
    sig = res['signals']
    if not sig:
        return None
    truth = sig.get('truth')
    rows = 3 if truth else 1
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(9, 2.6 * rows + 0.8),
                             squeeze=False)
    ax = axes[0, 0]
    ax.plot(sig['t'], sig['fe'][:, 2], 'k-', lw=1.2, label='reference Fe (servo_cf)')
    if sig['fm'] is not None:
        ax.plot(sig['t'], sig['fm'][:, 2], 'b-', lw=0.8, label='device, from currents '
                '(measured_cf)')
    if sig.get('fm_rel') is not None and GRAVITY_FEEDFORWARD.get(name):
        sel = np.zeros(len(sig['t']), bool)
        for a_, b_ in sig['episodes']:
            sel |= (sig['t'] >= a_) & (sig['t'] <= b_)
        ax.plot(sig['t'][sel], sig['fm_rel'][sel, 2], 'c.', ms=1.0,
                label='device minus static feed-forward G(X) (in contact)')
    if sig['fh'] is not None:
        ax.plot(sig['t'], sig['fh'][:, 2], 'r-', lw=0.8, label='felt by the hand '
                '(sim/interaction_wrench)')
    for a_, b_ in sig['episodes']:
        ax.axvspan(a_, b_, color='0.9', zorder=0)
    ax.set_ylabel('force z [N]')
    ax.set_title(f'{name}: force response (cf. paper Figs 9-11); grey: contact')
    ax.legend(loc='best', fontsize=7)
    ax.grid(True, alpha=0.3)
    if truth:
        ax = axes[1, 0]
        felt = truth['felt']
        ax.plot(truth['t'], np.linalg.norm(felt[:, :3], axis=1), 'r-', lw=0.7,
                label='|felt force| [N]')
        ax2 = ax.twinx()
        ax2.plot(truth['t'], 1000 * np.linalg.norm(felt[:, 3:], axis=1), 'm-', lw=0.5,
                 label='|felt torque| [mN m]')
        ax2.set_ylabel('|felt torque| [mN m]', color='m')
        for a_, b_ in truth['moves']:
            ax.axvspan(a_, b_, color='#dde8ff', zorder=0)
        ax.set_ylabel('|felt force| [N]', color='r')
        ax.set_title('ground truth: felt wrench; blue: free-space moves found in the true motion',
                     fontsize=9)
        ax.grid(True, alpha=0.3)
        ax = axes[2, 0]
        pos = truth['position'] - truth['position'][0]
        for i, c in enumerate('xyz'):
            ax.plot(truth['t'], 1000 * pos[:, i], lw=0.8, label=f'{c} [mm]')
        ax.set_ylabel('true TCP offset [mm]')
        ax.legend(loc='upper right', fontsize=7, ncol=3)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel('time [s]')
    fig.tight_layout()
    fname = f'fig_{name}.png'
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)
    return fname


def plot_apparent(results: dict[str, dict], out: Path) -> str | None:
    """Grouped bars: apparent mass (translations) and inertia (rotations) per strategy."""
    names = [n for n in results if results[n]['metrics'].get('apparent_mass')]
    if not names:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    width = 0.8 / len(names)
    for ax, key, axes_, scale, unit in ((axes[0], 'apparent_mass', fs.TRANSLATIONS, 1.0, 'kg'),
                                        (axes[1], 'apparent_inertia', fs.ROTATIONS, 1e3,
                                         '10^-3 kg m^2')):
        for j, n in enumerate(names):
            m = results[n]['metrics']
            vals = [(m.get(key) or {}).get(a) for a in axes_]
            errs = [((m.get('apparent_fit') or {}).get(a) or {}).get('mass_stderr') or 0.0
                    for a in axes_]
            x = np.arange(len(axes_)) + (j - (len(names) - 1) / 2) * width
            ax.bar(x, [scale * v if v is not None else 0.0 for v in vals], width,
                   yerr=[scale * e for e in errs], label=n, capsize=2)
            for xi, v in zip(x, vals, strict=True):
                if v is None:
                    ax.text(xi, 0, 'null', rotation=90, ha='center', va='bottom', fontsize=7)
        ax.set_xticks(np.arange(len(axes_)), axes_)
        ax.set_ylabel(f'{key.replace("_", " ")} [{unit}]')
        ax.axhline(0.0, color='k', lw=0.6)
        ax.grid(True, axis='y', alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle('what the hand feels of the device in free space (least-squares fit, '
                 'ground truth); 0 = fully compensated', fontsize=9)
    fig.tight_layout()
    fname = 'fig_apparent_dynamics.png'
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)
    return fname


def plot_felt_by_speed(results: dict[str, dict], out: Path) -> str | None:
    """Felt force and torque RMS per speed class of the moves, per strategy."""
    labels = [c for c in fs.SPEED_CLASSES
              if any((r['metrics'].get('felt_rms_by_speed') or {}).get(c)
                     for r in results.values())]
    if not labels:
        return None
    names = list(results)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    width = 0.8 / len(names)
    for ax, key, scale, unit in ((axes[0], 'force', 1.0, 'N'), (axes[1], 'torque', 1e3,
                                                                'mN m')):
        top = 0.0
        for j, n in enumerate(names):
            per = results[n]['metrics'].get('felt_rms_by_speed') or {}
            vals = [scale * per[c][key] if per.get(c) else 0.0 for c in labels]
            top = max(top, *vals)
            x = np.arange(len(labels)) + (j - (len(names) - 1) / 2) * width
            ax.bar(x, vals, width, label=n)
        ax.set_xticks(np.arange(len(labels)), [f'moves {c}' for c in labels], fontsize=8)
        ax.set_ylabel(f'felt {key} RMS [{unit}]')
        if top > 0.0:
            ax.set_yscale('log')
        ax.grid(True, axis='y', alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle('free-space felt wrench by move duration (ground truth)', fontsize=9)
    fig.tight_layout()
    fname = 'fig_felt_by_speed.png'
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)
    return fname


def plot_comparison(results: dict[str, dict], out: Path, window=(-0.2, 1.5)) -> str | None:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    drawn = False
    for name, res in results.items():
        sig = res['signals']
        if not sig or not sig['episodes']:
            continue
        f = sig['fh'] if sig['fh'] is not None else sig['fm']
        if f is None:
            continue
        t_on = sig['episodes'][0][0]
        sel = (sig['t'] >= t_on + window[0]) & (sig['t'] <= t_on + window[1])
        src = 'felt' if sig['fh'] is not None else 'measured_cf'
        ax.plot(sig['t'][sel] - t_on, f[sel, 2], lw=1.0, label=f'{name} ({src})')
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel('time after first contact onset [s]')
    ax.set_ylabel('force z [N]')
    ax.set_title('first contact, all strategies')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fname = 'fig_contact_comparison.png'
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)
    return fname


# --- report ---------------------------------------------------------------------------------

def metrics_doc_markdown() -> str:
    rows = ['| metric | unit | definition |', '|---|---|---|']
    rows += [f'| `{k}` | {u} | {d} |' for k, (u, d) in METRIC_DOCS.items()]
    return '\n'.join(rows)


def _summary(verdict: dict, keys, what: str) -> str:
    decided = [verdict[k] for k in keys if k in verdict]
    if decided and all(decided) and len(decided) == len(keys):
        return f'holds on every {what} metric'
    if decided and any(decided):
        return f'holds only partially on the {what} metrics'
    if decided:
        return f'does not hold on any decidable {what} metric'
    return f'cannot be decided on the {what} metrics (see nulls)'


def write_report(results: dict[str, dict], out: Path, p: Params) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    figs = {name: plot_strategy(name, res, out) for name, res in results.items()}
    comp = plot_comparison(results, out)
    extra = {'apparent': plot_apparent(results, out), 'speed': plot_felt_by_speed(results, out)}
    metrics = {'strategies': {n: {**r['metrics'], 'null_reasons': r['null_reasons'],
                                  'bag': r['bag'], 'scene': r.get('scene'),
                                  'moves': r.get('moves', [])}
                              for n, r in results.items()},
               'parameters': {**asdict(p), 'free_space': asdict(fs.FreeSpaceParams())}}
    for s in STRATEGIES:
        metrics['strategies'].setdefault(s, None)
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')

    names = list(results)
    md = ['# Force response per control strategy', '',
          'Generated by `python -m haptic_tools.report` from the recorded bags.', '',
          '## Sessions', '', '| strategy | bag | scene | topics (messages) | recorder drops |',
          '|---|---|---|---|---|']
    for n, r in results.items():
        topics = ', '.join(f'{k} ({v})' for k, v in r['topics'].items())
        md.append(f'| {n} | `{r["bag"]}` | {r.get("scene") or "unknown"} | {topics} | '
                  f'{_fmt(r["metrics"]["recorder_drops"])} |')
    md += ['', '## Metrics', '', '| metric | unit | ' + ' | '.join(names) + ' |',
           '|---|---|' + '---|' * len(names)]
    for k, (unit, _) in METRIC_DOCS.items():
        if k in NESTED_METRICS:
            continue
        md.append(f'| `{k}` | {unit} | '
                  + ' | '.join(_fmt(results[n]['metrics'].get(k)) for n in names) + ' |')
    md += ['', '## Free-space transparency by move speed', '',
           'Moves found in the true TCP motion, classed by their equivalent minimum-jerk '
           'duration (count per strategy in brackets). "along x" is the RMS of the felt '
           'component along the DoF over the moves along it; null there means no move along '
           'that DoF fell into that class for that strategy (classes are those of the motion '
           'as performed: a rotation scripted at 1 s often swings faster in the soft '
           'rotational grip).', ''] + speed_table(results)
    md += ['', '## Apparent dynamics the hand feels', '',
           'Least-squares fit of the true felt wrench against the true TCP acceleration, '
           'velocity and pose over the free-space moves along each DoF (value ± standard '
           'error, R² of the fit). Open loop adds no force of its own, so its apparent mass is '
           "the plant's; 0 would be a massless device.", ''] + apparent_table(results)
    reasons = [(n, k, v) for n in names for k, v in results[n]['null_reasons'].items()]
    if reasons:
        md += ['', '### Null metrics and why', '']
        md += [f'- {n}: `{k}` — {v}' for n, k, v in reasons]
    lines, verdict = ordering(results)
    dlines, dverdict = ordering(results, DEVICE_ORDER_METRICS)
    blines, bverdict = ordering(results, FREE_SPACE_ORDER_METRICS, BASELINE_CHAIN)
    flines, fverdict = ordering(results, FREE_SPACE_ORDER_METRICS, FULL_CHAIN)
    md += ['', "## Does the paper's ordering hold?", '',
           "The paper's ordering (open loop worst, computed torque better, computed torque "
           'with PI force feedback best) ' + _summary(verdict, ORDER_METRICS, 'felt-force')
           + '. Gravity compensation between open loop and computed torque on free-space '
           'transparency ' + _summary(bverdict, FREE_SPACE_ORDER_METRICS, 'free-space')
           + '; all four in order (open_loop > gravity_compensation > computed_torque > '
           'computed_torque_pi) ' + _summary(fverdict, FREE_SPACE_ORDER_METRICS, 'free-space')
           + '.', '',
           'Felt force (sim/interaction_wrench, lower is better), '
           f'{" > ".join(PAPER_CHAIN)}:', ''] + lines
    md += ['', f'Free space, {" > ".join(BASELINE_CHAIN)}:', ''] + blines
    md += ['', f'Free space, {" > ".join(FULL_CHAIN)}:', ''] + flines
    md += ['', 'Device force from currents (measured_cf minus the static feed-forward vs '
           f'servo_cf, lower is better), {" > ".join(PAPER_CHAIN)}:', '']
    md += dlines
    md += ['', '## Discussion', ''] + [f'{x}\n' for x in discussion(results, verdict, dverdict)]
    md += ['## Figures', '',
           'Per strategy: force along z over the session (reference, device force from '
           'currents, felt force; grey = contact episodes), the felt wrench magnitude with the '
           'free-space moves found in the true motion (blue), and the true TCP offset.', '']
    for n, f in figs.items():
        if f:
            md += [f'![{n}]({f})', '']
    if comp:
        md += ['The first contact of every strategy, aligned on its onset:', '',
               f'![first contact, all strategies]({comp})', '']
    if extra['speed']:
        md += ['Felt force and torque RMS per speed class of the moves (log scale):', '',
               f'![felt by speed]({extra["speed"]})', '']
    if extra['apparent']:
        md += ['Apparent mass (translations) and inertia (rotations) per strategy, with the '
               "fit's standard error:", '', f'![apparent dynamics]({extra["apparent"]})', '']
    md += ['## Metric definitions', '',
           'Fe = servo_cf, Fm = measured_cf, Fh = sim/interaction_wrench (forces at the TCP, '
           'base frame); contact metrics on the servo_cf stamps, free-space metrics on the '
           'ground-truth stamps. Parameters: '
           + ', '.join(f'{k} = {v}' for k, v in asdict(p).items()) + '; free space: '
           + ', '.join(f'{k} = {v}' for k, v in asdict(fs.FreeSpaceParams()).items()) + '.',
           '', metrics_doc_markdown(), '']
    (out / 'report.md').write_text('\n'.join(md))
    return metrics


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--bags', nargs='*', default=[],
                    help='bag directories, or directories containing bag directories')
    ap.add_argument('--bag', action='append', default=[], metavar='STRATEGY=DIR')
    ap.add_argument('--out', default='results')
    ap.add_argument('--scene', default=None,
                    help='virtual_env scene name or YAML of the sessions (default: the '
                         "bag's session.yaml / metadata `scene`)")
    for k, v in asdict(Params()).items():
        ap.add_argument('--' + k.replace('_', '-'), type=float, default=v)
    a = ap.parse_args(argv)
    p = Params(**{k: getattr(a, k) for k in asdict(Params())})
    pairs = [(None, b) for b in bag_io.find_bags(a.bags)]
    for spec in a.bag:
        name, _, d = spec.partition('=')
        if not d:
            ap.error(f'--bag expects STRATEGY=DIR, got {spec!r}')
        pairs.append((name, Path(d)))
    if not pairs:
        ap.error('no bags found')
    results: dict[str, dict] = {}
    for name, path in pairs:
        name = name or bag_strategy(path)
        key, i = name, 2
        while key in results:
            key, i = f'{name}_{i}', i + 1
        results[key] = analyse(path, p, scene=a.scene, strategy=name)
    rank = {s: i for i, s in enumerate(STRATEGIES)}
    results = dict(sorted(results.items(), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])))
    write_report(results, Path(a.out), p)
    print(f'wrote {Path(a.out) / "report.md"} and metrics.json for {", ".join(results)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
