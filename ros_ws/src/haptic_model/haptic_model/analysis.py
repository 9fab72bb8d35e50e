"""The paper's dynamic analysis (section 2.4) as a command.

    python -m haptic_model.analysis [--config device.yaml] [--out results/analysis]

A quintic motion of all six degrees of freedom (Fig. 3-4) is run at several speeds. For every
actuator the full model's force is split into its inertial, Coriolis/centrifugal and gravity
parts (Cartesian split of eq. 12b mapped to the joints: J^-T M X_dd, J^-T V, J^-T G), their
shares of the total are tabulated (peak and RMS), the simplified model of eq. (15) is compared
with the full one, and the link-mass lumping fraction of eq. (15) is fitted by least squares.
The paper's conclusion (Coriolis and centrifugal < 2 % of the total; gravity and inertia
dominate) is checked and printed, not assumed. Plots like Figs 3-6 go to ``--out``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
import json
from pathlib import Path
import sys

import numpy as np

from haptic_model.device import DeviceModel
from haptic_model.dynamics import cartesian_terms, inverse_dynamics
from haptic_model.kinematics import inverse_kinematics, jacobian
from haptic_model.paths import default_config_path
from haptic_model.trajectory import QuinticMotion

# Start and end offsets from home: x, y, z [m], rotation vector [rad]. Within the stroke.
MOTION_START = np.array([-0.015, 0.012, -0.015, 0.10, -0.08, -0.15])
MOTION_END = np.array([0.015, -0.012, 0.015, -0.10, 0.08, 0.15])
DURATIONS_S = (2.0, 1.0, 0.5, 0.3)
SAMPLE_RATE_HZ = 1000.0
CORIOLIS_SHARE_LIMIT = 0.02  # the paper's "less than 2 % of the total torque"


@dataclass(frozen=True)
class SpeedResult:
    """Decomposition of the full model along one motion, per actuator (arrays of shape (6,))."""

    duration_s: float
    time_s: np.ndarray  # (n,)
    legs_m: np.ndarray  # (n, 6)
    twist: np.ndarray  # (n, 6)
    inertial_n: np.ndarray  # (n, 6)
    velocity_product_n: np.ndarray  # (n, 6)
    gravity_n: np.ndarray  # (n, 6)
    simplified_n: np.ndarray  # (n, 6)
    poses: np.ndarray  # (n, 4, 4)

    @property
    def total_n(self) -> np.ndarray:
        return self.inertial_n + self.velocity_product_n + self.gravity_n

    def share(self, part: np.ndarray, kind: str) -> np.ndarray:
        """Peak or RMS of a part over the peak or RMS of the total, per actuator."""
        total = self.total_n
        if kind == 'peak':
            return np.max(np.abs(part), axis=0) / np.max(np.abs(total), axis=0)
        return np.sqrt(np.mean(part**2, axis=0)) / np.sqrt(np.mean(total**2, axis=0))

    def simplified_error(self) -> np.ndarray:
        """Largest |full - simplified| over the peak |full|, per actuator."""
        return np.max(np.abs(self.total_n - self.simplified_n), axis=0) / np.max(
            np.abs(self.total_n), axis=0
        )


def run_speed(device: DeviceModel, duration_s: float) -> SpeedResult:
    """Sample the motion of ``duration_s`` at 1 kHz and decompose the full model's forces."""
    motion = QuinticMotion(device.home_pose, MOTION_START, MOTION_END, duration_s)
    times = np.arange(0.0, duration_s + 1e-12, 1.0 / SAMPLE_RATE_HZ)
    n = len(times)
    legs, twists = np.empty((n, 6)), np.empty((n, 6))
    inertial, velocity, gravity, simplified = (np.empty((n, 6)) for _ in range(4))
    poses = np.empty((n, 4, 4))
    for k, t in enumerate(times):
        pose, twist, twist_dot = motion.sample(t)
        terms = cartesian_terms(device, pose, twist, 'full')
        jac_t_inv = np.linalg.inv(jacobian(device, pose).T)
        inertial[k] = jac_t_inv @ (terms.inertia @ twist_dot)
        velocity[k] = jac_t_inv @ terms.velocity_product
        gravity[k] = jac_t_inv @ terms.gravity
        simplified[k] = inverse_dynamics(device, pose, twist, twist_dot, model='simplified')
        legs[k] = inverse_kinematics(device, pose)
        twists[k] = twist
        poses[k] = pose
    return SpeedResult(
        duration_s, times, legs, twists, inertial, velocity, gravity, simplified, poses
    )


def fit_lumping_fraction(device: DeviceModel, results: list[SpeedResult]) -> float:
    """Least-squares link-mass fraction for eq. (15) over all samples of all speeds.

    The simplified force is affine in the fraction, so two evaluations per sample give the
    closed-form optimum (clipped to [0, 1]).
    """
    num = den = 0.0
    at_zero = replace(device, link_mass_fraction_to_actuator=0.0)
    at_one = replace(device, link_mass_fraction_to_actuator=1.0)
    for result in results:
        motion = QuinticMotion(device.home_pose, MOTION_START, MOTION_END, result.duration_s)
        for k, t in enumerate(result.time_s[::5]):
            pose, twist, twist_dot = motion.sample(t)
            base = inverse_dynamics(at_zero, pose, twist, twist_dot, model='simplified')
            slope = inverse_dynamics(at_one, pose, twist, twist_dot, model='simplified') - base
            residual = result.total_n[5 * k] - base
            num += float(slope @ residual)
            den += float(slope @ slope)
    return float(np.clip(num / den, 0.0, 1.0)) if den > 0 else 0.5


def summary_table(results: list[SpeedResult]) -> tuple[str, dict]:
    """Markdown table of shares per speed (worst actuator) and a JSON-ready dict."""
    lines = [
        '| duration [s] | peak |F| [N] | inertia peak/RMS share | Coriolis+centrifugal peak/RMS '
        'share | gravity peak/RMS share | simplified vs full, max error / peak |',
        '|---:|---:|---:|---:|---:|---:|',
    ]
    data = {}
    for r in results:
        shares = {
            name: {kind: float(np.max(r.share(part, kind))) for kind in ('peak', 'rms')}
            for name, part in (
                ('inertia', r.inertial_n),
                ('velocity_product', r.velocity_product_n),
                ('gravity', r.gravity_n),
            )
        }
        error = float(np.max(r.simplified_error()))
        peak = float(np.max(np.abs(r.total_n)))
        data[f'{r.duration_s:g}'] = {
            'peak_force_n': peak,
            'shares': shares,
            'simplified_error': error,
        }
        lines.append(
            f'| {r.duration_s:g} | {peak:.2f} | '
            f'{shares["inertia"]["peak"]:.1%} / {shares["inertia"]["rms"]:.1%} | '
            f'{shares["velocity_product"]["peak"]:.2%} / '
            f'{shares["velocity_product"]["rms"]:.2%} | '
            f'{shares["gravity"]["peak"]:.1%} / {shares["gravity"]["rms"]:.1%} | {error:.2%} |'
        )
    return '\n'.join(lines), data


def save_plots(results: list[SpeedResult], out: Path) -> list[Path]:
    """Figures 3-6 of the paper for the fastest motion that the paper's shape suggests."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    r = results[1] if len(results) > 1 else results[0]
    paths = []
    labels = ['x', 'y', 'z', 'rx', 'ry', 'rz']
    offsets = np.empty((len(r.time_s), 6))
    from scipy.spatial.transform import Rotation

    offsets[:, :3] = (r.poses[:, :3, 3] - r.poses[0, :3, 3]) * 1e3
    offsets[:, 3:] = Rotation.from_matrix(r.poses[:, :3, :3]).as_rotvec()
    figures = [
        (
            'fig3_platform_position.png',
            'Platform position (task space)',
            offsets,
            labels,
            'offset [mm] / [rad]',
        ),
        (
            'fig4_platform_velocity.png',
            'Platform velocity (task space)',
            np.c_[r.twist[:, :3] * 1e3, r.twist[:, 3:]],
            labels,
            '[mm/s] / [rad/s]',
        ),
        (
            'fig5_actuator_position.png',
            'Actuator positions (joint space)',
            r.legs_m * 1e3,
            [f'leg_{i + 1}' for i in range(6)],
            'q [mm]',
        ),
    ]
    for name, title, values, legend, unit in figures:
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(r.time_s, values)
        ax.set(title=f'{title}, {r.duration_s:g} s motion', xlabel='time [s]', ylabel=unit)
        ax.legend(legend, ncol=3, fontsize=8)
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        paths.append(out / name)
    leg = int(np.argmax(np.max(np.abs(r.total_n), axis=0)))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(r.time_s, r.total_n[:, leg], 'k', label='total (full model)')
    ax.plot(r.time_s, r.inertial_n[:, leg], label='inertial')
    ax.plot(r.time_s, r.gravity_n[:, leg], label='gravity')
    ax.plot(r.time_s, r.velocity_product_n[:, leg], label='Coriolis + centrifugal')
    ax.plot(r.time_s, r.simplified_n[:, leg], '--', label='simplified model (eq. 15)')
    ax.set(
        title=f'Force of actuator {leg + 1} (largest), {r.duration_s:g} s motion',
        xlabel='time [s]',
        ylabel='force [N]',
    )
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'fig6_actuator_force.png', dpi=110)
    plt.close(fig)
    paths.append(out / 'fig6_actuator_force.png')
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--config', type=Path, default=None, help='device.yaml (default: shipped)')
    parser.add_argument(
        '--out',
        type=Path,
        default=Path('results/analysis'),
        help='folder for the PNG plots and analysis.json',
    )
    parser.add_argument('--no-plots', action='store_true', help='table only')
    args = parser.parse_args(argv)
    device = DeviceModel.from_yaml(args.config or default_config_path('device.yaml'))

    results = [run_speed(device, d) for d in DURATIONS_S]
    table, data = summary_table(results)
    fraction = fit_lumping_fraction(device, results)
    tuned = replace(device, link_mass_fraction_to_actuator=fraction)
    tuned_errors = [float(np.max(run_speed(tuned, d).simplified_error())) for d in DURATIONS_S]
    worst_coriolis = max(v['shares']['velocity_product']['peak'] for v in data.values())
    holds = worst_coriolis < CORIOLIS_SHARE_LIMIT
    holds_at = [
        float(d)
        for d, v in data.items()
        if v['shares']['velocity_product']['peak'] < CORIOLIS_SHARE_LIMIT
    ]
    dominant = all(
        v['shares']['inertia']['peak'] + v['shares']['gravity']['peak'] > 0.9
        for v in data.values()
    )

    print('Dynamic analysis of the full model (section 2.4), worst actuator per column')
    print(table)
    print()
    print(
        f'Coriolis/centrifugal peak share, worst case: {worst_coriolis:.2%} '
        f'(paper: < {CORIOLIS_SHARE_LIMIT:.0%}) -> {"holds" if holds else "does NOT hold"} '
        f'for every speed; holds for the motions of '
        + (', '.join(f'{d:g} s' for d in holds_at) or 'no duration')
    )
    print(
        f'Gravity and inertia dominate (their peak shares sum > 90 %): '
        f'{"yes" if dominant else "no"}'
    )
    print(
        f'Link-mass lumping fraction: configured {device.link_mass_fraction_to_actuator:.3f}, '
        f'least-squares fit {fraction:.3f}; simplified-model error with the fit: '
        + ', '.join(f'{d:g} s {e:.2%}' for d, e in zip(DURATIONS_S, tuned_errors, strict=True))
    )

    args.out.mkdir(parents=True, exist_ok=True)
    report = {
        'speeds': data,
        'coriolis_share_worst': worst_coriolis,
        'paper_conclusion_holds': holds,
        'paper_conclusion_holds_for_durations_s': holds_at,
        'inertia_and_gravity_dominate': dominant,
        'lumping_fraction_configured': device.link_mass_fraction_to_actuator,
        'lumping_fraction_fit': fraction,
        'simplified_error_with_fit': dict(zip(map(str, DURATIONS_S), tuned_errors, strict=True)),
    }
    (args.out / 'analysis.json').write_text(json.dumps(report, indent=2))
    (args.out / 'analysis.md').write_text(table + '\n')
    if not args.no_plots:
        for path in save_plots(results, args.out):
            print(f'wrote {path}')
    print(f'wrote {args.out / "analysis.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
