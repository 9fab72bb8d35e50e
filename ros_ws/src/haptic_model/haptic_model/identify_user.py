"""Identify the hand impedance M x'' + d x' + k x = F from a 1-DoF excitation record.

Seed paper, section 3: the user holds the tool firmly (Factive = 0), a reference current of
varying frequency and amplitude drives the actuator (:func:`excitation_current`), force and
velocity are logged at 1 kHz, and Mh, dh, kh are fitted. Usage::

    python -m haptic_model.identify_user --csv FILE [--device-mass KG] [--window S]

``FILE`` has a header row with the columns ``time`` [s], ``force`` [N] (force the device
applies to the hand-tool system along +x) and ``velocity`` [m/s]; other columns are ignored.
Prints one JSON object. Exit code 2 on unusable input, with the file, row and column named.

Method: integrated (moving-window) equation error, no numerical differentiation. With
``X = int v dt`` and ``Y = int X dt`` and ``G = int F dt`` (cumulative Simpson), integrating
the model over every window [t_i, t_{i+L}] of L samples gives, exactly::

    M (v_{i+L} - v_i) + d (X_{i+L} - X_i) + k (Y_{i+L} - Y_i) + c (t_{i+L} - t_i) = G_{i+L} - G_i

``c`` absorbs the unknown rest position (``-k x0``) and any constant force (gravity residue,
a steady push). This is the model filtered on both sides by a boxcar of width W = L dt: the
acceleration is never formed, so velocity noise is not amplified, and the window keeps
frequencies up to ~1/(2 W) (default W = 10 ms: band up to 50 Hz). The linear least-squares
problem is solved with Huber-weighted iteratively re-weighted least squares (robust to spikes)
on column-scaled regressors; standard errors use a Newey-West (HAC) covariance because
overlapping windows make the residuals correlated over ~L samples. Optionally
(``coulomb_velocity`` > 0, ``--coulomb``) a column ``int tanh(v / v_c) dt`` adds the device's
Coulomb friction ``Fc``, which a linear fit would otherwise take for hand damping.

Identifiability. A parameter is flagged identifiable when its estimate is positive, its
relative standard error is at most 10 % and its term carries at least 1 % of the RMS windowed
force (below that, unmodelled effects of the same size, friction or an error in the device
mass, would swamp it even with noise-free data). For the paper's values the mass is not
identifiable at 1 kHz: Mh / dh = 0.05 / 1500 = 33 us, so even at the Nyquist frequency
(500 Hz, w = 3142 rad/s) |Mh w| / dh = w * 33 us = 0.10 - the inertial force is at most 10 % of
the damping force, and within a realistic excitation band (< 50 Hz, limited by the device's own
moving mass and the amplifier) below 1 %. Once a device mass of several hundred grams is
subtracted, the hand mass is a small difference of two large numbers. Damping dominates above
the corner k / d = 9.3 rad/s (1.5 Hz) and is always well identified; stiffness shows only
below a few Hz (k / (d w) = 1.5 Hz / f), so it needs excitation down to ~0.5 Hz and a record of
several such periods (>= 10 s).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import asdict, dataclass
from functools import lru_cache
import json
import math
from pathlib import Path
import sys

import numpy as np
from scipy.integrate import cumulative_simpson

from haptic_model.user import UserModelError

PARAMETERS = ('mass', 'damping', 'stiffness')
REQUIRED_COLUMNS = ('time', 'force', 'velocity')
REL_STD_ERROR_LIMIT = 0.10  # identifiable if the standard error is within 10 % of the value
MIN_TERM_FRACTION = 0.01  # ...and the parameter's term carries >= 1 % of the RMS force
MIN_WINDOWS = 4  # the fit needs this many windows' worth of record, at least
MIN_SAMPLES = 50


class IdentificationError(UserModelError):
    """The data cannot be fitted (too short, no excitation, rank deficient)."""


class CsvFormatError(IdentificationError):
    """The CSV file is unreadable or malformed; the message names file, row and column."""


@dataclass(frozen=True)
class UserModelFit:
    """Result of :func:`fit_user_model`. SI units; ``mass`` is the hand's (total - device)."""

    mass: float  # kg, hand mass = total_mass - device_mass
    damping: float  # N s/m
    stiffness: float  # N/m
    total_mass: float  # kg, moving mass of hand + device seen by the force
    device_mass: float  # kg, as given (subtracted)
    offset_force: float  # N, constant term c (rest-position offset, steady force)
    coulomb_force: float  # N, Fc of the Coulomb term Fc tanh(v / v_c); 0 if not fitted
    std_error: dict[str, float]  # same units as the parameters (HAC standard errors)
    relative_std_error: dict[str, float]  # std_error / |value| (inf if value is 0)
    term_fraction: dict[str, float]  # RMS of each term / RMS of the windowed force
    identifiable: dict[str, bool]
    r_squared: float  # of the windowed equation
    rms_residual: float  # N, windowed residual / window duration (a mean-force residual)
    condition_number: float  # of the column-scaled regressor matrix
    samples: int
    sample_period: float  # s, median
    window: float  # s, boxcar width W

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: non-finite numbers become None."""
        return _json_safe(asdict(self))


def fit_user_model(time: np.ndarray, force: np.ndarray, velocity: np.ndarray,
                   device_mass: float = 0.0, *, window: float = 0.010,
                   lowpass_hz: float = 0.0, coulomb_velocity: float = 0.0) -> UserModelFit:
    """Fit ``M a + d v + k x + c = F`` (M = device_mass + hand mass) to a 1-DoF record.

    ``coulomb_velocity`` [m/s] > 0 adds a Coulomb friction term ``Fc tanh(v / v_c)`` (the
    device's own friction, which a linear fit would take for extra damping: at the
    velocities of an identification record, Coulomb friction linearised is a large viscous
    coefficient). It is evaluated on the (low-passed) velocity, so keep ``v_c`` above the
    velocity's noise.

    ``time`` [s] strictly increasing, ``force`` [N], ``velocity`` [m/s], same length.
    ``window`` [s] is the boxcar width W; keep it <= 1 / (2 f_max) of the excitation.
    ``lowpass_hz`` > 0 first filters force and velocity with the same zero-phase 4th-order
    Butterworth low-pass: the equation is linear and time-invariant, so it still holds for the
    filtered signals, while encoder-quantisation noise in a differenced velocity (an
    errors-in-variables problem that biases M and k) is removed above the excitation band.
    Raises :class:`IdentificationError` on unusable data.
    """
    t = np.asarray(time, dtype=float).reshape(-1)
    F = np.asarray(force, dtype=float).reshape(-1)
    v = np.asarray(velocity, dtype=float).reshape(-1)
    if not (t.shape == F.shape == v.shape):
        raise IdentificationError(f'time, force, velocity lengths differ: {t.size}, {F.size}, '
                                  f'{v.size}')
    if not (math.isfinite(device_mass) and device_mass >= 0.0):
        raise IdentificationError(f'device mass must be >= 0 and finite, got {device_mass}')
    if not (math.isfinite(window) and window > 0.0):
        raise IdentificationError(f'window must be > 0 s, got {window}')
    if not (math.isfinite(coulomb_velocity) and coulomb_velocity >= 0.0):
        raise IdentificationError(f'coulomb velocity must be >= 0 m/s, got {coulomb_velocity}')
    for name, arr in (('time', t), ('force', F), ('velocity', v)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise IdentificationError(f'{name}[{bad[0]}] is not finite')
    if t.size < MIN_SAMPLES:
        raise IdentificationError(f'{t.size} samples: need at least {MIN_SAMPLES}')
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        i = int(np.flatnonzero(dt <= 0.0)[0]) + 1
        raise IdentificationError(f'time[{i}] = {t[i]} s is not after time[{i - 1}]')
    h = float(np.median(dt))
    if lowpass_hz < 0.0 or not math.isfinite(lowpass_hz) or lowpass_hz >= 0.5 / h:
        raise IdentificationError(f'lowpass must be in [0, {0.5 / h:g}) Hz, got {lowpass_hz}')
    if lowpass_hz > 0.0:
        from scipy.signal import butter, sosfiltfilt

        sos = butter(4, lowpass_hz, fs=1.0 / h, output='sos')
        F, v = sosfiltfilt(sos, F), sosfiltfilt(sos, v)
    L = max(2, round(window / h))
    if t.size < MIN_WINDOWS * L + 1:
        raise IdentificationError(f'{t.size} samples: need at least {MIN_WINDOWS * L + 1} for '
                                  f'a {L}-sample window')

    X = _cumint(v, t)  # position up to an offset, absorbed by c
    Y = _cumint(X, t)
    G = _cumint(F, t)
    columns = [v[L:] - v[:-L], X[L:] - X[:-L], Y[L:] - Y[:-L], t[L:] - t[:-L]]
    if coulomb_velocity > 0.0:
        H = _cumint(np.tanh(v / coulomb_velocity), t)
        columns.append(H[L:] - H[:-L])
    A = np.column_stack(columns)
    b = G[L:] - G[:-L]
    scale = np.sqrt(np.mean(A * A, axis=0))
    if np.any(scale[:3] == 0.0):
        raise IdentificationError('the velocity is constant: the record does not excite the '
                                  'hand')
    As = A / scale
    theta_s, w = _huber_irls(As, b)
    sw = np.sqrt(w)
    Aw, bw = As * sw[:, None], b * sw
    resid_w = bw - Aw @ theta_s
    cov_s = _hac_covariance(Aw, resid_w, lags=2 * L)
    theta = theta_s / scale
    se = np.sqrt(np.maximum(np.diag(cov_s), 0.0)) / scale
    sv = np.linalg.svd(As, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf

    total_mass, damping, stiffness, c = (float(x) for x in theta[:4])
    coulomb = float(theta[4]) if theta.size > 4 else 0.0
    hand_mass = total_mass - device_mass
    values = {'mass': hand_mass, 'damping': damping, 'stiffness': stiffness}
    std = {'mass': float(se[0]), 'damping': float(se[1]), 'stiffness': float(se[2])}
    if theta.size > 4:
        std['coulomb'] = float(se[4])
    rms_b = float(np.sqrt(np.mean(b * b)))
    # The hand-mass term is the part of the inertial term left after the device's.
    columns = {'mass': A[:, 0] * hand_mass, 'damping': A[:, 1] * damping,
               'stiffness': A[:, 2] * stiffness}
    frac = {k: float(np.sqrt(np.mean(col * col)) / rms_b) if rms_b > 0 else 0.0
            for k, col in columns.items()}
    rel = {k: (std[k] / abs(values[k]) if values[k] != 0.0 else math.inf) for k in PARAMETERS}
    ident = {k: bool(values[k] > 0.0 and rel[k] <= REL_STD_ERROR_LIMIT
                     and frac[k] >= MIN_TERM_FRACTION) for k in PARAMETERS}
    resid = b - A @ theta
    sst = float(np.sum((b - b.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid ** 2)) / sst if sst > 0.0 else math.nan
    return UserModelFit(
        mass=hand_mass, damping=damping, stiffness=stiffness, total_mass=total_mass,
        device_mass=float(device_mass), offset_force=c, coulomb_force=coulomb, std_error=std,
        relative_std_error=rel,
        term_fraction=frac, identifiable=ident, r_squared=r2,
        rms_residual=float(np.sqrt(np.mean((resid / A[:, 3]) ** 2))),
        condition_number=cond, samples=int(t.size), sample_period=h, window=L * h)


def excitation_current(t: np.ndarray | float, *, amplitude: float = 1.0,
                       f_min: float = 0.5, f_max: float = 40.0, duration: float = 10.0,
                       kind: str = 'multisine', tones: int = 24, ramp: float = 0.25
                       ) -> np.ndarray | float:
    """Identification reference [A, or any unit of ``amplitude``] of varying frequency/amplitude.

    ``multisine``: ``tones`` log-spaced sines between ``f_min`` and ``f_max`` [Hz], snapped to
    multiples of 1/duration (periodic record, no leakage), Schroeder phases (low crest factor),
    normalised so its peak is ``amplitude``. ``chirp``: exponential sweep f_min -> f_max over
    ``duration`` whose amplitude falls as (f_min / f)^0.5, so the displacement of a stiff,
    damped hand stays comparable across the sweep. Both fade in and out over ``ramp`` [s] so
    the device starts and ends at rest, and are 0 outside [0, duration].
    """
    if kind not in ('multisine', 'chirp'):
        raise ValueError(f"kind must be 'multisine' or 'chirp', got {kind!r}")
    if not (0.0 < f_min < f_max and duration > 0.0 and 0.0 <= 2.0 * ramp <= duration):
        raise ValueError('need 0 < f_min < f_max, duration > 0, 0 <= 2 ramp <= duration')
    tt = np.asarray(t, dtype=float)
    if kind == 'multisine':
        freqs, phases, norm = _multisine_table(f_min, f_max, duration, tones)
        y = np.sin(2.0 * np.pi * freqs * tt[..., None] + phases).sum(axis=-1) / norm
    else:
        rate = math.log(f_max / f_min) / duration
        phase = 2.0 * np.pi * f_min * np.expm1(rate * np.clip(tt, 0.0, duration)) / rate
        y = np.sin(phase) * np.exp(-0.5 * rate * np.clip(tt, 0.0, duration))
    if ramp > 0.0:
        edge = np.clip(np.minimum(tt, duration - tt) / ramp, 0.0, 1.0)
        y = y * (0.5 - 0.5 * np.cos(np.pi * edge))
    y = amplitude * np.where((tt >= 0.0) & (tt <= duration), y, 0.0)
    return float(y) if y.ndim == 0 else y


@lru_cache(maxsize=16)
def _multisine_table(f_min: float, f_max: float, duration: float, tones: int
                     ) -> tuple[np.ndarray, np.ndarray, float]:
    df = 1.0 / duration
    freqs = np.unique(np.maximum(np.round(np.geomspace(f_min, f_max, tones) / df), 1.0)) * df
    n = freqs.size
    phases = -np.pi * np.arange(n) * (np.arange(n) + 1) / n  # Schroeder
    grid = np.linspace(0.0, duration, max(20000, int(40 * f_max * duration)))
    peak = float(np.abs(np.sin(2.0 * np.pi * freqs * grid[:, None] + phases).sum(axis=1)).max())
    return freqs, phases, peak


def _cumint(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    # Simpson, not trapezoid: the trapezoid's gain error (w h / 2) / tan(w h / 2) hits the
    # integrated columns but not the Delta-v column, biasing the mass by ~0.5 % at 40 Hz and
    # ~10 % at 200 Hz (1 kHz sampling); Simpson cuts that by an order of magnitude or more.
    return cumulative_simpson(y, x=t, initial=0.0)


def _huber_irls(A: np.ndarray, b: np.ndarray, iterations: int = 20
                ) -> tuple[np.ndarray, np.ndarray]:
    """Huber M-estimate (tuning 1.345 x MAD scale) by iteratively re-weighted least squares."""
    w = np.ones_like(b)
    theta = np.linalg.lstsq(A, b, rcond=None)[0]
    for _ in range(iterations):
        r = b - A @ theta
        s = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        if s <= 0.0:
            break
        u = np.abs(r) / (1.345 * s)
        w = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1.0))
        sw = np.sqrt(w)
        new = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)[0]
        done = np.allclose(new, theta, rtol=1e-9, atol=0.0)
        theta = new
        if done:
            break
    return theta, w


def _hac_covariance(A: np.ndarray, r: np.ndarray, lags: int) -> np.ndarray:
    """Newey-West covariance of the LS estimate (Bartlett kernel, ``lags`` samples)."""
    n, p = A.shape
    Z = A * r[:, None]
    S = Z.T @ Z
    for lag in range(1, min(lags, n - 1) + 1):
        G = Z[lag:].T @ Z[:-lag]
        S += (1.0 - lag / (lags + 1.0)) * (G + G.T)
    S *= n / max(n - p, 1)
    inv = np.linalg.pinv(A.T @ A)
    return inv @ S @ inv


def _json_safe(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def read_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read ``time, force, velocity`` columns; :class:`CsvFormatError` names file/row/column.

    Rows are counted as in a spreadsheet: the header is row 1.
    """
    try:
        with open(path, newline='', encoding='utf-8') as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise CsvFormatError(f'{path}: cannot read: {exc.strerror}') from exc
    except (csv.Error, UnicodeDecodeError) as exc:
        raise CsvFormatError(f'{path}: not a CSV file: {exc}') from exc
    if not rows:
        raise CsvFormatError(f'{path}: empty file (need a header with {REQUIRED_COLUMNS})')
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise CsvFormatError(f'{path}: row 1: missing column(s) {missing} (header: {rows[0]})')
    index = {c: header.index(c) for c in REQUIRED_COLUMNS}
    data = {c: np.empty(len(rows) - 1) for c in REQUIRED_COLUMNS}
    n = 0
    for row_no, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue  # blank line (often the last)
        for c, j in index.items():
            if j >= len(row):
                raise CsvFormatError(f'{path}: row {row_no}, column {c!r}: missing value')
            try:
                value = float(row[j])
            except ValueError:
                raise CsvFormatError(f'{path}: row {row_no}, column {c!r}: not a number: '
                                     f'{row[j]!r}') from None
            if not math.isfinite(value):
                raise CsvFormatError(f'{path}: row {row_no}, column {c!r}: not finite: '
                                     f'{row[j]!r}')
            data[c][n] = value
        if n > 0 and not data['time'][n] > data['time'][n - 1]:
            raise CsvFormatError(f"{path}: row {row_no}, column 'time': {data['time'][n]} s is "
                                 f"not after the previous row's {data['time'][n - 1]} s")
        n += 1
    t, F, v = (data[c][:n] for c in REQUIRED_COLUMNS)
    if n < MIN_SAMPLES:
        raise CsvFormatError(f'{path}: {n} data rows: need at least {MIN_SAMPLES}')
    dt = np.diff(t)
    h = float(np.median(dt))
    # Windows are counted in samples: a gap or a burst would change their length.
    bad = np.flatnonzero((dt > 1.5 * h) | (dt < h / 1.5))
    if bad.size:
        i = int(bad[0])
        raise CsvFormatError(f"{path}: row {i + 3}, column 'time': step {dt[i]:.6g} s vs a "
                             f'median sample period of {h:.6g} s (sampling must be uniform '
                             'to within a factor 1.5)')
    return t, F, v


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='identify_user', description='Fit the hand impedance M a + d v + k x = F '
        '(seed paper, eq. 14) to a CSV record; print one JSON object.')
    parser.add_argument('--csv', required=True, type=Path,
                        help='columns time [s], force [N, device on hand-tool, +x], '
                        'velocity [m/s]')
    parser.add_argument('--device-mass', type=float, default=0.0, metavar='KG',
                        help='moving device mass along x to subtract [kg] (default 0)')
    parser.add_argument('--window', type=float, default=0.010, metavar='S',
                        help='integration window W [s] (default 0.010; keep <= 1/(2 f_max))')
    parser.add_argument('--coulomb', type=float, default=0.0, metavar='M_PER_S',
                        help='fit a Coulomb friction term Fc tanh(v / this) as well (0 = off; '
                        'e.g. 0.002)')
    parser.add_argument('--lowpass', type=float, default=0.0, metavar='HZ',
                        help='zero-phase low-pass of force and velocity before the fit '
                        '(0 = off; use ~2 f_max for velocities differenced from encoders)')
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on a usage error, 0 on --help
        return int(exc.code or 0)
    try:
        if not (math.isfinite(args.device_mass) and args.device_mass >= 0.0):
            raise IdentificationError(f'--device-mass must be >= 0 kg, got {args.device_mass}')
        t, F, v = read_csv(args.csv)
        try:
            fit = fit_user_model(t, F, v, args.device_mass, window=args.window,
                                 lowpass_hz=args.lowpass, coulomb_velocity=args.coulomb)
        except CsvFormatError:
            raise
        except IdentificationError as exc:
            raise IdentificationError(f'{args.csv}: {exc}') from exc
    except UserModelError as exc:
        print(f'identify_user: error: {exc}', file=sys.stderr)
        return 2
    print(json.dumps(fit.to_dict(), allow_nan=False))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
