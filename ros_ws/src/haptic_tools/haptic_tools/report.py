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
Metric definitions and their computation: haptic_tools.metrics (METRIC_DOCS,
:func:`~haptic_tools.metrics.analyse_series`); figures: haptic_tools.figures; this module
reads the bags, compares the strategies and writes the report.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
import json
from pathlib import Path
import sys

from haptic_tools import bag_io
from haptic_tools import free_space as fs
from haptic_tools.figures import (
    plot_apparent,
    plot_comparison,
    plot_felt_by_speed,
    plot_strategy,
)
from haptic_tools.metrics import (  # noqa: F401  (the report's public names, kept here)
    BASELINE_CHAIN,
    DEVICE_ORDER_METRICS,
    FREE_SPACE_ORDER_METRICS,
    FULL_CHAIN,
    GRAVITY_FEEDFORWARD,
    METRIC_DOCS,
    NESTED_METRICS,
    NO_FELT,
    ORDER_METRICS,
    PAPER_CHAIN,
    STRATEGIES,
    Params,
    analyse,
    analyse_series,
    bag_strategy,
    episodes,
    step_response,
    strategy_from_name,
)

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
