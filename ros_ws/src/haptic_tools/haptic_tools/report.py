"""Report from recorded bags: metrics.json, Figs 9-11 style plots and report.md (ROS-free).

    python -m haptic_tools.report --bags bags/ --out results/
    python -m haptic_tools.report --bag open_loop=bags/a --bag computed_torque_pi=bags/b

Strategy of a bag: `--bag STRATEGY=DIR`, else metadata.yaml custom_data `strategy` (written by
recorder_node's `strategy` parameter), else `strategy` in a sidecar DIR/session.yaml, else a
known strategy name contained in the directory name, else the directory name itself.

Signals (all at the TCP, base frame, resampled on the servo_cf stamps): reference Fe
(servo_cf), device force from currents Fm (measured_cf), felt force Fh
(sim/interaction_wrench, simulation only), TCP speed (|measured_cv.linear|, else finite
differences of measured_cp / sim/true_pose). Metric definitions: METRIC_DOCS below.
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

from haptic_tools import bag_io  # noqa: E402

STRATEGIES = ('open_loop', 'computed_torque', 'computed_torque_pi')
# Lower is better for all of these; the paper's ordering is open_loop > ct > ct_pi.
ORDER_METRICS = ('free_space_felt_force_rms', 'contact_force_error_rms', 'contact_overshoot',
                 'settling_time')
# Fm also carries the feed-forward (gravity, inertia, friction), so in free space it is not an
# error: free_space_device_force_rms is reported but not ranked.
DEVICE_ORDER_METRICS = ('device_contact_force_error_rms', 'device_contact_overshoot',
                        'device_settling_time')
BASELINE_WINDOW_S = 0.3  # Fm baseline before a contact onset

METRIC_DOCS = {
    'free_space_felt_force_rms': (
        'N', 'RMS of |Fh| (felt force magnitude) over free-space motion samples: '
        '|Fe| < free_force_threshold and TCP speed > speed_threshold (transparency).'),
    'contact_force_error_rms': (
        'N', 'RMS of |Fh - Fe| over the steady part (last steady_fraction) of every '
        'contact episode.'),
    'contact_overshoot': (
        'ratio', 'Mean over contact episodes of max(0, (max Fh.n - F_ss) / F_ss), n = unit '
        'direction of the mean Fe of the episode, F_ss = mean Fe.n over its steady part.'),
    'settling_time': (
        's', 'Mean over contact episodes of the time from contact onset until Fh.n stays '
        'within +-settle_band*F_ss of F_ss to the end of the episode (null if it never '
        'does).'),
    'free_space_device_force_rms': (
        'N', 'RMS of |Fm - mean Fm| over the free-space motion samples: how much the actuator '
        'wrench varies in free space (the compensation at work, not an error; not ranked).'),
    'device_contact_force_error_rms': (
        'N', 'As contact_force_error_rms with Fm - Fm0 for Fh, Fm0 = mean Fm over the '
        f'{BASELINE_WINDOW_S} s before the contact onset (the feed-forward at rest).'),
    'device_contact_overshoot': ('ratio', 'As contact_overshoot with Fm - Fm0 for Fh.'),
    'device_settling_time': ('s', 'As settling_time with Fm - Fm0 for Fh.'),
    'device_force_tracking_rms': ('N', 'RMS of |Fm - Fe| over all samples.'),
    'contact_reference_force': ('N', 'Mean steady reference F_ss over contact episodes.'),
    'contact_episodes': ('-', 'Contact episodes: |Fe| > contact_force_threshold for at least '
                         'min_contact_s (gaps < 50 ms merged).'),
    'free_space_samples': ('-', 'Number of free-space motion samples.'),
    'tcp_speed_rms': ('m/s', 'RMS TCP speed over the session.'),
    'duration': ('s', 'Span of the servo_cf stamps.'),
    'recorder_drops': ('-', 'Messages the recorder counted as dropped (null: not recorded '
                       'by recorder_node).'),
}

FELT = 'sim/interaction_wrench'
NO_FELT = ('no sim/interaction_wrench in the bag (real device: the force the hand feels is '
           'not measured; felt force and transparency need the simulation ground truth)')


@dataclass
class Params:
    free_force_threshold: float = 0.5    # N, |Fe| below: free space
    contact_force_threshold: float = 1.0  # N, |Fe| above: contact
    speed_threshold: float = 0.005       # m/s, moving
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
    err_sq, overs, settles, unsettled = [], [], [], 0
    for a, b in eps:
        n = fe[a:b].mean(axis=0)
        n /= np.linalg.norm(n)
        ts = t[a] + (1.0 - p.steady_fraction) * (t[b - 1] - t[a])
        steady = slice(a + int(np.searchsorted(t[a:b], ts)), b)
        f_ss = float(np.mean(fe[steady] @ n))
        err_sq.append(np.sum((f[steady] - fe[steady]) ** 2, axis=1))
        over, settle = step_response(t[a:b], f[a:b] @ n, f_ss, p.settle_band)
        overs.append(over)
        if settle is None:
            unsettled += 1
        else:
            settles.append(settle)
    names = ('contact_force_error_rms', 'contact_overshoot', 'settling_time')
    keys = [k if not prefix else f'{prefix}_{k}' for k in names]
    out[keys[0]] = float(np.sqrt(np.mean(np.concatenate(err_sq))))
    out[keys[1]] = float(np.mean(overs))
    out[keys[2]] = float(np.mean(settles)) if settles else None
    if unsettled:
        why[keys[2]] = (f'{unsettled} of {len(eps)} contact episodes never stayed within '
                        f'+-{100 * p.settle_band:.0f}% of the steady reference'
                        + (' (mean over the settled ones)' if settles else ''))


def _speed(series: dict, t_grid) -> tuple[np.ndarray | None, str]:
    cv = series.get('measured_cv')
    if cv is not None and cv.fields['linear'].shape[1] == 3:
        v = np.linalg.norm(cv.fields['linear'], axis=1)
        return np.interp(t_grid, cv.t, v), 'measured_cv'
    for name in ('measured_cp', 'sim/true_pose'):
        s = series.get(name)
        if s is not None and len(s) > 2:
            dp = np.diff(s.fields['position'], axis=0)
            dt = np.maximum(np.diff(s.t), 1e-9)
            v = np.linalg.norm(dp, axis=1) / dt
            return np.interp(t_grid, s.t[1:], v), f'finite differences of {name}'
    return None, ''


def _relative_to_baseline(t, fm, free, eps) -> np.ndarray:
    """Fm minus the actuators' wrench at rest: per contact episode, its mean over the
    BASELINE_WINDOW_S before the onset; elsewhere, its mean over free-space samples.

    Fm includes the feed-forward (device weight, inertia, friction): compared with Fe as it
    is, every computed-torque run would look 30 N off. What the contact adds is the change.
    """
    out = fm - (fm[free].mean(axis=0) if free.any() else fm.mean(axis=0))
    for a, b in eps:
        before = (t >= t[a] - BASELINE_WINDOW_S) & (t < t[a])
        if before.any():
            out[a:b] = fm[a:b] - fm[before].mean(axis=0)
    return out


def analyse(path: Path, p: Params) -> dict:
    """Metrics, null reasons and resampled signals of one bag."""
    meta = bag_io.read_metadata(path)
    names = [x['topic_metadata']['name'] for x in meta['topics_with_message_count']]
    resolved = {base: bag_io.match_topic(names, base) for base in bag_io.DEFAULT_TOPICS}
    raw = bag_io.load_series(path, [r for r in resolved.values() if r])
    series = {base: raw[r] for base, r in resolved.items() if r in raw and len(raw[r])}
    m: dict = dict.fromkeys(METRIC_DOCS)
    why: dict[str, str] = {}
    rec = bag_io.session_info(path).get('recorder_summary')
    if rec:
        m['recorder_drops'] = json.loads(rec).get('drops_total')
    else:
        why['recorder_drops'] = 'bag not written by recorder_node (no drop accounting)'
    res = {'bag': str(path), 'topics': {b: len(s) for b, s in series.items()},
           'metrics': m, 'null_reasons': why, 'signals': {}}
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
    speed, speed_src = _speed(series, t)
    res['signals'] = {'t': t - t0, 'fe': fe, 'fm': fm, 'fh': fh, 'speed': speed}
    pos = series.get('measured_cp') or series.get('sim/true_pose')
    if pos is not None:
        res['signals']['z'] = (pos.t - t0, pos.fields['position'][:, 2])

    fe_mag = np.linalg.norm(fe, axis=1)
    if speed is None:
        free = np.zeros(len(t), bool)
        why_free = 'no TCP velocity or pose topic to tell when the tool moves'
    else:
        m['tcp_speed_rms'] = _rms(speed)
        free = (fe_mag < p.free_force_threshold) & (speed > p.speed_threshold)
        why_free = (f'no samples with |Fe| < {p.free_force_threshold} N and speed '
                    f'({speed_src}) > {p.speed_threshold} m/s')
    m['free_space_samples'] = int(free.sum())
    eps = episodes(t, fe_mag > p.contact_force_threshold, p.min_contact_s)
    m['contact_episodes'] = len(eps)
    res['signals']['episodes'] = [(float(t[a] - t0), float(t[b - 1] - t0)) for a, b in eps]
    why_contact = (f'no contact episode (|Fe| > {p.contact_force_threshold} N for '
                   f'>= {p.min_contact_s} s)')
    if eps:
        f_ss = []
        for a, b in eps:
            n = fe[a:b].mean(axis=0)
            f_ss.append(float(np.linalg.norm(n)))
        m['contact_reference_force'] = float(np.mean(f_ss))
    else:
        why['contact_reference_force'] = why_contact

    fm_rel = None if fm is None else _relative_to_baseline(t, fm, free, eps)
    for force, prefix, missing in ((fh, '', NO_FELT),
                                   (fm_rel, 'device', 'no measured_cf in the bag')):
        keys = ('free_space_felt_force_rms' if not prefix else 'free_space_device_force_rms',)
        keys += tuple(k if not prefix else f'{prefix}_{k}' for k in
                      ('contact_force_error_rms', 'contact_overshoot', 'settling_time'))
        if force is None:
            for k in keys:
                why[k] = missing
            continue
        if free.any():
            baseline = 0.0 if not prefix else force[free].mean(axis=0)
            m[keys[0]] = _rms(np.linalg.norm(force[free] - baseline, axis=1))
        else:
            why[keys[0]] = why_free
        if eps:
            _contact_metrics(t, fe, force, eps, p, prefix, m, why)
        else:
            for k in keys[1:]:
                why[k] = why_contact
    if fm is not None:
        m['device_force_tracking_rms'] = _rms(np.linalg.norm(fm - fe, axis=1))
    else:
        why['device_force_tracking_rms'] = 'no measured_cf in the bag'
    if speed is None:
        why['tcp_speed_rms'] = why_free
    return res


# --- text -----------------------------------------------------------------------------------

def _fmt(v) -> str:
    if v is None:
        return 'null'
    if isinstance(v, int):
        return str(v)
    return f'{v:.4g}'


def ordering(results: dict[str, dict], keys=ORDER_METRICS) -> tuple[list[str], dict]:
    """Per metric: does open_loop > computed_torque > computed_torque_pi hold?"""
    lines, verdict = [], {}
    for k in keys:
        vals = {s: results[s]['metrics'].get(k) if s in results else None for s in STRATEGIES}
        if any(v is None for v in vals.values()):
            miss = [s for s, v in vals.items() if v is None]
            lines.append(f'- `{k}`: not decidable (null or missing for {", ".join(miss)}).')
            continue
        ol, ct, pi = (vals[s] for s in STRATEGIES)
        nums = f'open_loop {_fmt(ol)}, computed_torque {_fmt(ct)}, computed_torque_pi {_fmt(pi)}'
        fails = []
        if not ct < ol:
            fails.append('computed_torque is not better than open_loop')
        if not pi < ct:
            fails.append('computed_torque_pi is not better than computed_torque')
        verdict[k] = not fails
        lines.append(f'- `{k}` [{METRIC_DOCS[k][0]}]: {nums} — '
                     + ('ordering holds.' if not fails else 'does not hold: '
                        + '; '.join(fails) + '.'))
    return lines, verdict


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
        out.append(f'Bags for {", ".join(missing)} are missing, so the paper\'s three-way '
                   'comparison can only be made partially.')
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

    ff = pair('free_space_felt_force_rms', 'open_loop', 'computed_torque')
    if ff:
        if ff[1] < ff[0]:
            out.append(f'Computed-torque feed-forward lowers the free-space felt force from '
                       f'{_fmt(ff[0])} N to {_fmt(ff[1])} N ({_change(*ff)}): the model '
                       'compensates part of the device inertia, friction and gravity the user '
                       'otherwise pushes.')
        else:
            out.append(f'Computed-torque feed-forward does not lower the free-space felt force '
                       f'({_fmt(ff[0])} N open loop vs {_fmt(ff[1])} N): the compensation '
                       'model does not match the simulated device dynamics well enough, or the '
                       'acceleration/velocity estimates it uses add noise.')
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
                    and k in ORDER_METRICS + DEVICE_ORDER_METRICS})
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
    has_z = 'z' in sig
    fig, axes = plt.subplots(2 if has_z else 1, 1, sharex=True, figsize=(8, 5 if has_z else 3.5),
                             squeeze=False)
    ax = axes[0, 0]
    ax.plot(sig['t'], sig['fe'][:, 2], 'k-', lw=1.2, label='reference Fe (servo_cf)')
    if sig['fm'] is not None:
        ax.plot(sig['t'], sig['fm'][:, 2], 'b-', lw=0.9, label='device, from currents '
                '(measured_cf)')
    if sig['fh'] is not None:
        ax.plot(sig['t'], sig['fh'][:, 2], 'r-', lw=0.9, label='felt by the hand '
                '(sim/interaction_wrench)')
    for a, b in sig['episodes']:
        ax.axvspan(a, b, color='0.9', zorder=0)
    ax.set_ylabel('force z [N]')
    ax.set_title(f'{name}: force response (cf. paper Figs 9-11)')
    ax.legend(loc='best', fontsize=8)
    ax.grid(True, alpha=0.3)
    if has_z:
        tz, z = sig['z']
        axes[1, 0].plot(tz, 1000 * z, 'g-', lw=0.9)
        axes[1, 0].set_ylabel('TCP z [mm]')
        axes[1, 0].grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel('time [s]')
    fig.tight_layout()
    fname = f'fig_{name}.png'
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


def write_report(results: dict[str, dict], out: Path, p: Params) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    figs = {name: plot_strategy(name, res, out) for name, res in results.items()}
    comp = plot_comparison(results, out)
    metrics = {'strategies': {n: {**r['metrics'], 'null_reasons': r['null_reasons'],
                                  'bag': r['bag']} for n, r in results.items()},
               'parameters': asdict(p)}
    for s in STRATEGIES:
        metrics['strategies'].setdefault(s, None)
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')

    names = list(results)
    md = ['# Force response per control strategy', '',
          'Generated by `python -m haptic_tools.report` from the recorded bags.', '',
          '## Sessions', '', '| strategy | bag | topics (messages) | recorder drops |',
          '|---|---|---|---|']
    for n, r in results.items():
        topics = ', '.join(f'{k} ({v})' for k, v in r['topics'].items())
        md.append(f'| {n} | `{r["bag"]}` | {topics} | {_fmt(r["metrics"]["recorder_drops"])} |')
    md += ['', '## Metrics', '', '| metric | unit | ' + ' | '.join(names) + ' |',
           '|---|---|' + '---|' * len(names)]
    for k, (unit, _) in METRIC_DOCS.items():
        md.append(f'| `{k}` | {unit} | '
                  + ' | '.join(_fmt(results[n]['metrics'].get(k)) for n in names) + ' |')
    reasons = [(n, k, v) for n in names for k, v in results[n]['null_reasons'].items()]
    if reasons:
        md += ['', '### Null metrics and why', '']
        md += [f'- {n}: `{k}` — {v}' for n, k, v in reasons]
    lines, verdict = ordering(results)
    dlines, dverdict = ordering(results, DEVICE_ORDER_METRICS)
    decided = list(verdict.values())
    if decided and all(decided) and len(decided) == len(ORDER_METRICS):
        summary = "The paper's ordering (open loop worst, computed torque better, " \
                  'computed torque with PI force feedback best) holds on every felt-force metric.'
    elif decided and any(decided):
        summary = "The paper's ordering holds only partially on the felt-force metrics."
    elif decided:
        summary = "The paper's ordering does not hold on any decidable felt-force metric."
    else:
        summary = "The paper's ordering cannot be decided on the felt force (see nulls)."
    md += ['', "## Does the paper's ordering hold?", '', summary, '',
           'Felt force (sim/interaction_wrench, lower is better):', ''] + lines
    md += ['', 'Device force from currents (measured_cf vs servo_cf, lower is better):', '']
    md += dlines
    md += ['', '## Discussion', ''] + [f'{x}\n' for x in discussion(results, verdict, dverdict)]
    md += ['## Figures', '']
    for n, f in figs.items():
        if f:
            md += [f'![{n}]({f})', '']
    if comp:
        md += [f'![first contact, all strategies]({comp})', '']
    md += ['## Metric definitions', '',
           'Fe = servo_cf, Fm = measured_cf, Fh = sim/interaction_wrench (forces at the TCP, '
           'base frame), resampled on the servo_cf stamps. Parameters: '
           + ', '.join(f'{k} = {v}' for k, v in asdict(p).items()) + '.', '',
           metrics_doc_markdown(), '']
    (out / 'report.md').write_text('\n'.join(md))
    return metrics


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--bags', nargs='*', default=[],
                    help='bag directories, or directories containing bag directories')
    ap.add_argument('--bag', action='append', default=[], metavar='STRATEGY=DIR')
    ap.add_argument('--out', default='results')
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
        results[key] = analyse(path, p)
    write_report(results, Path(a.out), p)
    print(f'wrote {Path(a.out) / "report.md"} and metrics.json for {", ".join(results)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
