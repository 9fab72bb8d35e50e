"""Metrics of one recorded session (ROS-free): the one place they are computed.

:func:`analyse_series` computes every metric of METRIC_DOCS from the signals of one run, for
bags (:func:`analyse`, used by haptic_tools.report) and for in-memory runs
(haptic_bringup.robustness). Signals (all at the TCP, base frame): reference Fe (servo_cf),
device force from currents Fm (measured_cf), felt wrench Fh (sim/interaction_wrench) and the
true TCP pose (sim/true_pose), the last two simulation ground truth. Contact metrics are
computed on the servo_cf stamps. Free space is decided from ground truth only
(haptic_tools.free_space): the true TCP pose against the scene's geometry, never from the
controller's own pose estimate or the reference rendered from it.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path

import numpy as np

from haptic_tools import bag_io, run_stability
from haptic_tools import free_space as fs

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
