"""Was a session stable? A verdict from ground truth (ROS-free).

A run is ``stable`` when all three hold:

* **bounded**: every felt wrench and true pose sample is finite, the felt force never exceeds
  ``max_force`` (100 N: the renderer's own clamp, ten times the device's weight, far above
  anything a session asks for) and the true TCP stays within ``max_excursion`` (50 mm) of its
  start -- beyond the controller's 45 mm workspace wall it has run away;
* **no growing oscillation**: the felt force's oscillation -- its content above
  ``oscillation_hz`` (10 Hz: above what a hand does on purpose; even a 0.3 s minimum-jerk move
  has little content there), as RMS over consecutive ``window`` (0.25 s) windows -- never
  grows over ``growth_windows`` (4, i.e. 1 s) consecutive windows by a factor
  ``growth_factor`` (2) to above ``oscillation_floor`` (3 N). An impact on a wall rings down;
  an unstable loop rings up. (Stable sessions stay at 1-1.5 N of this content, also with
  0.2 s moves; the unstable runs seen -- inertia compensation 1.5, a borrowed calibration --
  reach 5-68 N. A 1 N floor called a run of fast moves after a slow one a growing
  oscillation.)
* **at rest after release**: if the hand lets go (the felt wrench is exactly zero from some
  point to the end, for at least ``rest_window``), the true TCP speed (|v| + 0.1 m |w|) over
  the last ``rest_window`` (0.5 s) has an RMS below ``rest_speed`` (5 mm/s). The released
  device is the hard case for compensation (no hand damping, negative apparent mass with a
  lagged acceleration estimate); a device that keeps moving or chatters is not at rest. A run
  without a release passes this check (reported as null).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from haptic_tools import free_space as fs


@dataclass(frozen=True)
class StabilityParams:
    max_force: float = 100.0  # N
    max_excursion: float = 0.05  # m
    oscillation_hz: float = 10.0  # Hz, high-pass of the felt force
    window: float = 0.25  # s
    growth_windows: int = 4
    growth_factor: float = 2.0
    oscillation_floor: float = 3.0  # N
    rest_window: float = 0.5  # s
    rest_speed: float = 0.005  # m/s


def _growing(t, force, held, p: StabilityParams) -> tuple[bool, float]:
    """(growing oscillation?, largest window RMS of the oscillation) over the held samples."""
    if held.sum() < 20:
        return False, 0.0
    dt = float(np.median(np.diff(t)))
    sos = butter(2, p.oscillation_hz, btype='highpass', fs=1.0 / dt, output='sos')
    per = max(int(round(p.window / dt)), 1)
    env = []
    for a, b in fs._runs(held):
        if b - a < 3 * per:
            continue
        hp = sosfiltfilt(sos, force[a:b], axis=0)
        mag = np.linalg.norm(hp, axis=1)
        n = (b - a) // per
        env.append(np.sqrt(np.mean(mag[:n * per].reshape(n, per) ** 2, axis=1)))
    peak = max((float(e.max()) for e in env if len(e)), default=0.0)
    k = p.growth_windows
    for e in env:
        for i in range(len(e) - k + 1):
            w = e[i:i + k]
            if (np.all(np.diff(w) > 0) and w[-1] >= p.growth_factor * w[0]
                    and w[-1] >= p.oscillation_floor):
                return True, peak
    return False, peak


def assess(t, felt, positions, quaternions, p: StabilityParams | None = None) -> dict:
    """The verdict and its parts for one run (ground-truth felt wrench and true TCP poses on
    the stamps ``t``); see the module docstring."""
    p = p or StabilityParams()
    t = np.asarray(t, dtype=float)
    felt = np.asarray(felt, dtype=float)
    pos = np.asarray(positions, dtype=float)
    finite = bool(np.all(np.isfinite(felt)) and np.all(np.isfinite(pos))
                  and np.all(np.isfinite(quaternions)))
    out = {'stable': False, 'bounded': False, 'growing_oscillation': None, 'at_rest': None,
           'max_felt_force': None, 'max_excursion': None, 'max_oscillation': None,
           'rest_speed_rms': None, 'parameters': asdict(p)}
    if not finite or len(t) < 10:
        out['reason'] = 'non-finite felt wrench or pose' if not finite else 'too few samples'
        return out
    force = np.linalg.norm(felt[:, :3], axis=1)
    out['max_felt_force'] = float(force.max())
    out['max_excursion'] = float(np.linalg.norm(pos - pos[0], axis=1).max())
    out['bounded'] = bool(out['max_felt_force'] <= p.max_force
                          and out['max_excursion'] <= p.max_excursion)
    held = np.any(felt != 0.0, axis=1)
    growing, peak = _growing(t, felt[:, :3], held, p)
    out['growing_oscillation'] = growing
    out['max_oscillation'] = peak
    # Release: exactly zero felt wrench from some sample to the end.
    released_from = len(t)
    while released_from > 0 and not held[released_from - 1]:
        released_from -= 1
    at_rest = True
    if held.any() and t[-1] - t[min(released_from, len(t) - 1)] >= p.rest_window:
        kin = fs.tcp_kinematics(t, pos, quaternions)
        last = (t >= t[-1] - p.rest_window) & kin.valid
        speed = kin.speed()[last]
        out['rest_speed_rms'] = float(np.sqrt(np.mean(speed ** 2))) if speed.size else None
        at_rest = out['rest_speed_rms'] is not None and out['rest_speed_rms'] < p.rest_speed
        out['at_rest'] = bool(at_rest)
    out['stable'] = bool(out['bounded'] and not growing and at_rest)
    return out
