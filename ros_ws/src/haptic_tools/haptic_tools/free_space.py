"""Free-space transparency from ground truth (ROS-free): moves, felt force per speed, and the
apparent mass, damping and inertia the hand feels.

Everything here is computed from the simulation's ground truth only -- ``sim/true_pose`` (the
true TCP pose) and ``sim/interaction_wrench`` (the wrench the tool exerts on the hand) -- and
the scene geometry, never from what the controller estimates (``measured_cp``, or ``servo_cf``
rendered from it): a controller that misjudges its own pose must not be able to pick the
samples it is judged on.

* :func:`tcp_kinematics`: pose coordinates, twist and twist rate of the true TCP as *period
  means*. The simulator's felt wrench of a sample is its mean over the period that ends at the
  sample's stamp (haptic_driver.sim_device), so the kinematics are taken over the same period:
  mean velocity ``(p_k - p_(k-1)) / T`` and mean acceleration ``(v(t_k) - v(t_(k-1))) / T``.
  Nothing is filtered: the true pose is exact, so its differences are clean, while a zero-phase
  low-pass on both sides (exact for a linear model) smears the steps of Coulomb friction --
  with 8-20 Hz it put the open-loop z mass 10-20 % high.
* :func:`scene_contact`: which true poses touch the scene (burr clearance below a margin, or
  any wrench when the scene is rendered at the true pose -- the shaft included).
* :func:`find_moves`: moves found in the true motion, not in any script, per DoF: runs of its
  speed above a threshold (a reversal or a stop ends one), long enough in reach and time, at
  least a quarter of that DoF's largest move (so the ringing of a soft grip is not a move) and
  half of what any other DoF reaches meanwhile (so the tilt a translation couples in is not a
  rotation move). A diagonal motion is a move of each DoF it moves. A move's *duration* is
  its equivalent minimum-jerk duration ``1.875 * path / peak speed`` (exact for the quintic
  blends of haptic_model.user.IntendedMotion, the script format).
* :func:`fit_apparent_dynamics`: per DoF i, least squares over the samples of its
  single-axis moves (the other DoF of its kind reach less than a quarter of it: away from home
  the mass matrix couples x, y and z, and a diagonal move cannot tell M_yy from M_yz) of
  ``-F_i = m_i a_i + d_i v_i + c_i tanh(v_i / v_c) + k_i x_i + f_0`` for translations;
  ``m_i`` is the apparent mass, ``d_i`` the apparent damping, ``c_i`` a Coulomb force,
  ``k_i x_i + f_0`` the position-dependent static force (gravity). Rotations about the TCP
  replace ``k_i x_i`` by all six pose coordinates (the weight's torque about the TCP follows
  the tilt and the position) and add the three translational accelerations: a rotation is
  coupled with translation through the 40 mm tool offset (``M[rx, y] = 0.016 kg m``) and the
  TCP accelerates a little even in a stiff grip. Without these terms the open-loop rx inertia
  came out 60 % low; with all of them in the translations too, the tilt that accompanies a
  translation (soft rotational grip) is collinear with its acceleration and took 30 % of a
  short session's x mass. A DoF moved at a single speed lets ``k_i x_i`` and ``m_i a_i`` trade
  (their shapes are alike in an out-and-back move: variance inflation ~16, mass 20 % off);
  with two speeds the inflation is ~1.4. The fit is null above ``max_inflation`` (10), and
  when its standard error exceeds ``max_relative_stderr`` of the value. Checked against the
  Cartesian mass matrix of the full Lagrangian model: in open loop (which adds no force of
  its own) the fit recovers the plant's M within 1-7 % per DoF (test_free_space).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np
from scipy.spatial.transform import Rotation

AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
TRANSLATIONS = AXES[:3]
ROTATIONS = AXES[3:]
ROTATION_LENGTH_M = 0.1
"""Length that makes rotations comparable with translations: 0.1 rad counts as 10 mm (a
rotation of 0.2 rad about the TCP moves the legs about as far as a 15-20 mm translation)."""
QUINTIC_PEAK = 1.875  # peak / mean speed of a minimum-jerk (quintic) move: 30/16

# Speed classes of the moves by equivalent duration [s]: label -> [low, high).
SPEED_CLASSES: dict[str, tuple[float, float]] = {
    'under 0.4 s': (0.0, 0.4),
    '0.4-0.75 s': (0.4, 0.75),
    '0.75-1.5 s': (0.75, 1.5),
    'over 1.5 s': (1.5, math.inf),
}


class FreeSpaceError(ValueError):
    """Inputs that cannot be analysed (shapes, non-monotonic time)."""


@dataclass(frozen=True)
class FreeSpaceParams:
    """Thresholds of the free-space analysis (SI units)."""

    contact_margin: float = 0.0005  # m, burr clearance below this counts as (near) contact
    contact_guard: float = 0.05  # s, samples this close to a contact do not count as free
    # Translations in m, m/s; rotations weighed with ROTATION_LENGTH_M (0.03 rad/s ~ 3 mm/s).
    moving_speed: float = 0.003  # m/s: a DoF moves above this
    min_peak_speed: float = 0.01  # m/s: slower runs are drift, not moves
    min_reach: float = 0.003  # m: shorter runs are not moves
    reach_share: float = 0.25  # of the DoF's largest move: smaller runs are ringing
    axis_share: float = 0.5  # of the largest reach of any DoF meanwhile: smaller is coupling
    pure_share: float = 0.25  # the fit uses moves where the others of its kind reach less
    min_move_duration: float = 0.05  # s
    coulomb_speed: float = 0.002  # m/s (rotations: /ROTATION_LENGTH_M), tanh width
    min_fit_samples: int = 200  # samples of moves along a DoF needed for its fit
    max_relative_stderr: float = 0.3  # an apparent mass with a larger standard error is null
    max_inflation: float = 10.0  # variance inflation of the acceleration term above: null


@dataclass(frozen=True)
class Kinematics:
    """True TCP kinematics, period means on the sample stamps (NaN where undefined).

    ``pose`` (n, 6): position [m] and rotation vector [rad] of ``R R_ref^T`` (base frame,
    R_ref = the first sample); ``twist`` (n, 6) [m/s, rad/s]; ``accel`` (n, 6)."""

    t: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    accel: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return np.all(np.isfinite(self.accel), axis=1) & np.all(np.isfinite(self.pose), axis=1)

    def speed(self) -> np.ndarray:
        """|v| + ROTATION_LENGTH_M |w| [m/s] (NaN where undefined)."""
        return (np.linalg.norm(self.twist[:, :3], axis=1)
                + ROTATION_LENGTH_M * np.linalg.norm(self.twist[:, 3:], axis=1))


@dataclass(frozen=True)
class Move:
    """One free-space move found in the true motion: samples [i0, i1)."""

    i0: int
    i1: int
    start: float  # s
    span: float  # s, time from first to last moving sample
    duration: float  # s, equivalent minimum-jerk duration 1.875 path / peak speed of its DoF
    peak_speed: float  # m/s of its DoF (rotations weighed with ROTATION_LENGTH_M)
    path: np.ndarray  # (6,) path length of every DoF over the move [m, rad]
    axes: tuple[str, ...]  # the DoF that moves (one)
    pure: bool = True  # the other DoF of its kind (translations / rotations) reach < pure_share

    @property
    def speed_class(self) -> str:
        return speed_class(self.duration)

    def summary(self) -> dict:
        return {'start': round(self.start, 4), 'duration': round(self.duration, 4),
                'span': round(self.span, 4), 'peak_speed': round(self.peak_speed, 5),
                'axes': list(self.axes), 'pure': self.pure, 'speed_class': self.speed_class,
                'path': {a: round(float(v), 6) for a, v in zip(AXES, self.path, strict=True)}}


@dataclass
class AxisFit:
    """Least-squares apparent dynamics of one DoF (None: not identified, see ``reason``)."""

    axis: str
    samples: int = 0
    mass: float | None = None  # kg (rotations: kg m^2)
    mass_stderr: float | None = None
    damping: float | None = None  # N s/m (rotations: N m s/rad)
    coulomb: float | None = None  # N (rotations: N m)
    r2: float | None = None
    inertial_share: float | None = None  # RMS(m a) / RMS(force variation)
    inflation: float | None = None  # variance inflation factor of the acceleration term
    reason: str | None = None
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict:
        keys = ('samples', 'mass', 'mass_stderr', 'damping', 'coulomb', 'r2', 'inertial_share',
                'inflation')
        return {k: (None if getattr(self, k) is None else
                    (getattr(self, k) if k == 'samples' else float(f'{getattr(self, k):.6g}')))
                for k in keys}


def speed_class(duration: float) -> str:
    for label, (low, high) in SPEED_CLASSES.items():
        if low <= duration < high:
            return label
    raise FreeSpaceError(f'move duration {duration!r} s is not a finite positive number')


# --- kinematics -----------------------------------------------------------------------------

def tcp_kinematics(t, positions, quaternions, max_gap_factor: float = 1.5) -> Kinematics:
    """Period-mean kinematics of the TCP from poses at stamps ``t`` (quaternions x, y, z, w).

    Value k describes the period (t[k-1], t[k]]: position and rotation at its middle, mean
    twist over it, mean twist rate over it. Undefined (NaN) at the first two samples and
    around any gap longer than ``max_gap_factor`` times the median period.
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(positions, dtype=float)
    q = np.asarray(quaternions, dtype=float)
    n = len(t)
    if p.shape != (n, 3) or q.shape != (n, 4):
        raise FreeSpaceError(f'need positions (n, 3) and quaternions (n, 4) for {n} stamps, '
                             f'got {p.shape} and {q.shape}')
    pose = np.full((n, 6), np.nan)
    twist = np.full((n, 6), np.nan)
    accel = np.full((n, 6), np.nan)
    if n < 4:
        return Kinematics(t, pose, twist, accel)
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise FreeSpaceError('pose stamps must be strictly increasing')
    rot = Rotation.from_quat(q)
    phi = (rot * rot[0].inv()).as_rotvec()
    # Mean twist over each period (k-1, k]: exact for the position, exact for a constant rate
    # for the rotation (base-frame rotation vector of R_k R_(k-1)^T).
    v_mid = np.empty((n - 1, 6))
    v_mid[:, :3] = np.diff(p, axis=0) / dt[:, None]
    v_mid[:, 3:] = (rot[1:] * rot[:-1].inv()).as_rotvec() / dt[:, None]
    pose[1:, :3] = 0.5 * (p[1:] + p[:-1])
    pose[1:, 3:] = 0.5 * (phi[1:] + phi[:-1])
    twist[1:] = v_mid
    # Instantaneous twist at the stamps, linear between period midpoints; mean rate over a
    # period = difference of the instantaneous twists at its ends / its length.
    w_next = dt[1:] / (dt[:-1] + dt[1:])
    v_at = v_mid[:-1] * w_next[:, None] + v_mid[1:] * (1.0 - w_next)[:, None]  # at t[1..n-2]
    accel[2:n - 1] = np.diff(v_at, axis=0) / dt[1:-1, None]
    gap = dt > max_gap_factor * float(np.median(dt))
    for k in np.flatnonzero(gap):  # period k+1 spans the gap
        lo, hi = max(k, 0), min(k + 3, n)
        twist[k + 1] = np.nan
        accel[lo:hi] = np.nan
        pose[k + 1] = np.nan
    return Kinematics(t, pose, twist, accel)


def resample(kin: Kinematics, t) -> Kinematics:
    """The kinematics on other stamps (linear; NaN outside or across NaN)."""
    t = np.asarray(t, dtype=float)
    if len(kin.t) == len(t) and np.array_equal(kin.t, t):
        return kin

    def one(values):
        out = np.empty((len(t), values.shape[1]))
        for j in range(values.shape[1]):
            out[:, j] = np.interp(t, kin.t, values[:, j], left=np.nan, right=np.nan)
        return out

    return Kinematics(t, one(kin.pose), one(kin.twist), one(kin.accel))


# --- contact from the scene geometry --------------------------------------------------------

def scene_contact(positions, quaternions, scene, margin: float) -> np.ndarray:
    """Per true TCP pose: does the tool touch the scene (or come within ``margin`` of it)?

    ``scene`` is a virtual_env Scene (or a name/path for ``resolve_scene``). The scene is
    rendered at the true poses with virtual_env's own renderer (burr proxy and shaft), and
    the burr's clearance is checked against ``margin``.
    """
    from virtual_env.renderer import Renderer
    from virtual_env.scene import resolve_scene

    if isinstance(scene, str):
        scene = resolve_scene(scene)
    renderer = Renderer(scene)
    p = np.ascontiguousarray(positions, dtype=float)
    mats = Rotation.from_quat(np.asarray(quaternions, dtype=float)).as_matrix()
    contact = np.zeros(len(p), bool)
    zero = np.zeros(3)
    for k in range(len(p)):
        clearance, _, _ = renderer.clearance(p[k])
        wrench = renderer.render(p[k], mats[k], zero)
        contact[k] = (clearance < margin or renderer.waiting_free or wrench is None
                      or bool(np.any(wrench != 0.0)))
    return contact


def dilate(mask: np.ndarray, t: np.ndarray, seconds: float) -> np.ndarray:
    """``mask`` widened by ``seconds`` on both sides (on stamps ``t``)."""
    if seconds <= 0.0 or not mask.any():
        return mask.copy()
    idx = np.flatnonzero(mask)
    out = mask.copy()
    lo = np.searchsorted(t, t[idx] - seconds, side='left')
    hi = np.searchsorted(t, t[idx] + seconds, side='right')
    delta = np.zeros(len(t) + 1, int)
    np.add.at(delta, lo, 1)
    np.add.at(delta, hi, -1)
    out |= np.cumsum(delta)[:-1] > 0
    return out


# --- moves ----------------------------------------------------------------------------------

def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    idx = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(idx[::2].tolist(), idx[1::2].tolist(), strict=True))


WEIGHTS = np.array([1.0, 1.0, 1.0, ROTATION_LENGTH_M, ROTATION_LENGTH_M, ROTATION_LENGTH_M])


def find_moves(kin: Kinematics, free: np.ndarray, p: FreeSpaceParams) -> list[Move]:
    """Moves of each DoF in the free-space samples of the true motion (module docstring).

    Per DoF: runs where its speed exceeds ``moving_speed`` (a reversal or a stop passes
    below it and ends the move), reaching at least ``min_reach`` and ``reach_share`` of that
    DoF's largest move (the ringing of a soft grip after a move is not a move) and
    ``axis_share`` of the largest reach of any DoF over the same samples, peaking above
    ``min_peak_speed``, lasting ``min_move_duration``. A diagonal motion is a move of each DoF
    it moves.
    """
    usable = free & kin.valid
    twist = np.nan_to_num(kin.twist, nan=0.0) * WEIGHTS
    pose = kin.pose * WEIGHTS
    candidates = []
    for i in range(len(AXES)):
        v = twist[:, i]
        for i0, i1 in _runs(usable & (np.abs(v) > p.moving_speed)):
            t = kin.t[i0:i1]
            if len(t) < 3 or t[-1] - t[0] < p.min_move_duration:
                continue
            peak = float(np.abs(v[i0:i1]).max())
            reach = float(np.ptp(pose[i0:i1, i]))
            if peak < p.min_peak_speed or reach < p.min_reach:
                continue
            dt = np.diff(kin.t[i0 - 1:i1])  # period lengths (i0 >= 2: kinematics valid)
            path = float(np.sum(np.abs(v[i0:i1]) * dt))
            candidates.append((i, i0, i1, peak, reach, path))
    largest = {i: max((c[4] for c in candidates if c[0] == i), default=0.0) for i in range(6)}
    moves = []
    for i, i0, i1, peak, reach, path in candidates:
        if reach < p.reach_share * largest[i]:
            continue
        # Another DoF moving further at the same time (a rotation coupled into a translation
        # through the tool offset) makes this one a side effect, not a move of its own.
        reaches = np.ptp(pose[i0:i1], axis=0)
        if reach < p.axis_share * float(reaches.max()):
            continue
        kind = slice(0, 3) if i < 3 else slice(3, 6)
        others = np.delete(reaches[kind], i % 3)
        pure = bool(np.all(others < p.pure_share * reach))
        all_paths = np.sum(np.abs(kin.twist[i0:i1]) * np.diff(kin.t[i0 - 1:i1])[:, None],
                           axis=0)
        moves.append(Move(i0, i1, float(kin.t[i0]), float(kin.t[i1 - 1] - kin.t[i0]),
                          QUINTIC_PEAK * path / peak, peak, all_paths, (AXES[i],), pure))
    moves.sort(key=lambda m: (m.i0, AXES.index(m.axes[0])))
    return moves


def move_mask(n: int, moves: list[Move], axis: str | None = None,
              speed_label: str | None = None, pure: bool = False) -> np.ndarray:
    mask = np.zeros(n, bool)
    for m in moves:
        if ((axis is None or axis in m.axes)
                and (speed_label is None or m.speed_class == speed_label)
                and (m.pure or not pure)):
            mask[m.i0:m.i1] = True
    return mask


# --- felt force per speed -------------------------------------------------------------------

def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x)))


def felt_by_speed(felt: np.ndarray, moves: list[Move]) -> dict:
    """Per speed class: moves, RMS |force| [N], RMS |torque| [N m] over their samples, and
    per DoF the RMS of that felt component over the class's moves along that DoF."""
    out = {}
    n = len(felt)
    for label in SPEED_CLASSES:
        sel = move_mask(n, moves, speed_label=label)
        count = sum(1 for m in moves if m.speed_class == label)
        if not count:
            continue
        per_axis = {}
        for i, ax in enumerate(AXES):
            s = move_mask(n, moves, ax, label)
            per_axis[ax] = _rms(felt[s, i]) if s.any() else None
        out[label] = {'moves': count, 'samples': int(sel.sum()),
                      'force': _rms(np.linalg.norm(felt[sel, :3], axis=1)),
                      'torque': _rms(np.linalg.norm(felt[sel, 3:], axis=1)),
                      'axis': per_axis}
    return out


# --- apparent dynamics ----------------------------------------------------------------------

def fit_apparent_dynamics(kin: Kinematics, felt: np.ndarray, moves: list[Move],
                          p: FreeSpaceParams) -> dict[str, AxisFit]:
    """Per DoF, the least-squares fit of the module docstring over the moves along it."""
    felt = np.asarray(felt, dtype=float)
    if felt.shape != (len(kin.t), 6):
        raise FreeSpaceError(f'felt wrench must be ({len(kin.t)}, 6), got {felt.shape}')
    ok = kin.valid & np.all(np.isfinite(felt), axis=1)
    fits = {}
    for i, ax in enumerate(AXES):
        fit = AxisFit(ax)
        fits[ax] = fit
        sel = move_mask(len(felt), moves, ax, pure=True) & ok
        fit.samples = int(sel.sum())
        if fit.samples < p.min_fit_samples:
            along = sum(1 for m in moves if ax in m.axes)
            fit.reason = (f'{fit.samples} samples of single-axis free-space moves along {ax} '
                          f'(need {p.min_fit_samples}; {along} moves along {ax} in all): '
                          + ('that DoF was not excited' if not along else
                             'it moved only together with another DoF of its kind, whose '
                             'coupling (the mass matrix is not diagonal away from home) the '
                             'per-axis fit cannot separate'))
            continue
        width = p.coulomb_speed if i < 3 else p.coulomb_speed / ROTATION_LENGTH_M
        a, v = kin.accel[sel], kin.twist[sel]
        cols = [a[:, i], v[:, i], np.tanh(v[:, i] / width), np.ones(fit.samples)]
        # Translations: their own coordinate. Rotations: all six (gravity's torque about the
        # TCP follows the tilt and the position) and the translational accelerations.
        coupled = range(6) if i >= 3 else (i,)
        cols += [kin.pose[sel, j] - kin.pose[sel, j].mean() for j in coupled]
        if i >= 3:
            cols += [a[:, j] for j in range(3)]
        A = np.column_stack(cols)
        y = -felt[sel, i]
        # A coordinate that does not move (below 1 nm / 1 nrad: rounding) carries nothing.
        keep = np.ptp(A, axis=0) > 1e-9
        keep[:4] = True
        A = A[:, keep]
        scale = np.abs(A).max(axis=0)
        scale[scale == 0.0] = 1.0
        As = A / scale
        coef, _, rank, _ = np.linalg.lstsq(As, y, rcond=None)
        if rank < A.shape[1]:
            fit.reason = (f'ill-conditioned fit along {ax} (rank {rank} of {A.shape[1]}): the '
                          'regressors are not independent in these moves')
            continue
        resid = y - As @ coef
        dof = max(fit.samples - rank, 1)
        cov = np.linalg.inv(As.T @ As) * float(resid @ resid) / dof
        coef = coef / scale
        stderr = np.sqrt(np.maximum(np.diag(cov), 0.0)) / scale
        var = float(np.var(y))
        fit.r2 = 1.0 - float(np.var(resid)) / var if var > 0 else None
        fit.inertial_share = (float(np.std(coef[0] * a[:, i]) / math.sqrt(var))
                              if var > 0 else None)
        fit.damping, fit.coulomb = float(coef[1]), float(coef[2])
        fit.mass_stderr = float(stderr[0])
        mass = float(coef[0])
        if abs(fit.mass_stderr) > p.max_relative_stderr * max(abs(mass), 1e-12):
            fit.reason = (f'apparent {"mass" if i < 3 else "inertia"} along {ax} not '
                          f'identifiable: {mass:.4g} +- {fit.mass_stderr:.2g} (standard error '
                          f'> {100 * p.max_relative_stderr:.0f} %): too little acceleration '
                          'in the moves along it')
            continue
        # How much of the acceleration the basic regressors explain (rate, Coulomb, constant,
        # own coordinate): moves at one speed only let the position term and the inertia
        # trade against each other. (The coupling terms of the rotations are left out: they
        # correlate with the acceleration by design, which biases nothing.)
        basic = np.column_stack([v[:, i], np.tanh(v[:, i] / width), np.ones(fit.samples),
                                 kin.pose[sel, i] - kin.pose[sel, i].mean()])
        basic /= np.where(np.abs(basic).max(axis=0) > 0, np.abs(basic).max(axis=0), 1.0)
        others, _, _, _ = np.linalg.lstsq(basic, a[:, i], rcond=None)
        left = float(np.var(a[:, i] - basic @ others))
        fit.inflation = float(np.var(a[:, i]) / left) if left > 0 else math.inf
        if fit.inflation > p.max_inflation:
            fit.reason = (f'apparent {"mass" if i < 3 else "inertia"} along {ax} not '
                          f'separable from the position-dependent force (variance inflation '
                          f'{fit.inflation:.0f} > {p.max_inflation:.0f}): move it at more than '
                          'one speed')
            continue
        fit.mass = mass
    return fits


def apparent_metrics(fits: dict[str, AxisFit]) -> tuple[dict, dict[str, str]]:
    """metrics.json fields (apparent_mass, _damping, _inertia, _rotational_damping, _fit) and
    the reasons of their nulls (keys like ``apparent_mass.y``)."""
    why: dict[str, str] = {}
    out = {'apparent_mass': {}, 'apparent_damping': {}, 'apparent_inertia': {},
           'apparent_rotational_damping': {}, 'apparent_fit': {}}
    for ax, fit in fits.items():
        rot = ax in ROTATIONS
        mkey = 'apparent_inertia' if rot else 'apparent_mass'
        dkey = 'apparent_rotational_damping' if rot else 'apparent_damping'
        out[mkey][ax] = fit.mass
        out[dkey][ax] = fit.damping if fit.mass is not None else None
        out['apparent_fit'][ax] = fit.summary()
        if fit.reason:
            why[f'{mkey}.{ax}'] = fit.reason
            why[f'{dkey}.{ax}'] = fit.reason
    return out, why


__all__ = [
    'AXES',
    'AxisFit',
    'FreeSpaceError',
    'FreeSpaceParams',
    'Kinematics',
    'Move',
    'SPEED_CLASSES',
    'apparent_metrics',
    'dilate',
    'felt_by_speed',
    'find_moves',
    'fit_apparent_dynamics',
    'move_mask',
    'resample',
    'scene_contact',
    'speed_class',
    'tcp_kinematics',
]
