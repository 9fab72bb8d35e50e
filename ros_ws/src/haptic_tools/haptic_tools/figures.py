"""The report's figures (ROS-free, matplotlib Agg): Figs 9-11 style plots per strategy, the
contact comparison, the felt force per speed class and the apparent dynamics."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from haptic_tools import free_space as fs  # noqa: E402
from haptic_tools.metrics import GRAVITY_FEEDFORWARD  # noqa: E402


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
