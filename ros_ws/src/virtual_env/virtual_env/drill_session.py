"""Scripted drilling sessions on the voxel tooth (ROS-free): a simulated trainee, the score,
the pictures.

    python -m virtual_env.drill_session --out results/drilling

runs two sessions on the ``drill_tooth`` scene at 1 kHz (device time, in-process against
:class:`renderer.Renderer`, the same code the node runs) and writes ``metrics.json`` (one
score per session, :func:`score.drilling_score`) and a before/after figure per session:

* ``class_1``: a class I cavity on the occlusal surface through the caries. The trainee cuts
  the outline and depth the lesion asks for (:func:`prepare_cavity`: vertical cuts over the
  caries' footprint, each as deep as the caries under it), then cleans up what caries is
  left within reach (:func:`chase_remaining_caries`). The hand moves its aim at <= 10 mm/s
  and pushes the burr with at most ``push_force`` (1 N, the clinical range). Nothing but the
  caries' own labels guides it, so it works on any labelled volume.
* ``too_deep``: continuing from that cavity, the trainee keeps drilling straight down through
  the cavity floor until the pulp is exposed (or a time limit); its score covers both parts.

The hand model: the TCP is held at most ``push_force / k`` beyond the proxy towards the aim
(a hand that presses the burr with a bounded force), its lateral part first (a hand that
keeps the burr on the line of its aim); when the rendered force exceeds
``yield_force`` (the shaft meets a wall of the cavity) the hand eases off, moving its aim
back to the burr.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
import math
from pathlib import Path
import sys

import numpy as np

from .drilling import RPM
from .renderer import Renderer, Tool
from .scene import resolve_scene
from .score import drilling_score, plot_cavity
from .tissue import CARIES

EYE = np.eye(3)
HOME = np.array([0.0, 0.0, 0.20881468525362276])


@dataclass(frozen=True)
class Trainee:
    """The simulated hand."""

    push_force: float = 1.0  # N, most the hand presses the burr towards its aim
    yield_force: float = 3.0  # N, the hand backs off (aim back to the burr) above this
    hand_speed: float = 0.010  # m/s, fastest motion of the aim
    target_timeout: float = 1.0  # s, give a caries target up after this long
    time_limit: float = 300.0  # s, whole excavation
    burr_speed: float = 200_000 * RPM  # rad/s


class ScriptedHand:
    """Drives a renderer one 1 ms cycle at a time towards an aim point."""

    def __init__(self, renderer: Renderer, trainee: Trainee, dt: float = 0.001):
        self.r = renderer
        self.t = trainee
        self.dt = dt
        self.aim = renderer.proxy.copy() if renderer.initialised else HOME.copy()
        self.tcp = self.aim.copy()
        self.k = float(renderer.tooth.object.tissue('enamel').stiffness)
        self.tcp_prev = self.tcp.copy()
        self.yielded = False

    def step(self, goal: np.ndarray) -> np.ndarray:
        d = goal - self.aim
        n = float(np.linalg.norm(d))
        step = self.t.hand_speed * self.dt
        self.aim = goal.copy() if n <= step else self.aim + d * (step / n)
        p = self.r.proxy.copy() if self.r.initialised else self.aim
        e = self.aim - p
        L = float(np.linalg.norm(e))
        reach = self.t.push_force / self.k
        if L <= reach:
            self.tcp = self.aim.copy()
        else:
            # the hand holds the line of its aim first (laterally stiff), then pushes along it:
            # the burr cuts back towards the aim's vertical instead of sliding down a cusp
            lat = np.array([e[0], e[1], 0.0])
            n_lat = float(np.linalg.norm(lat))
            if n_lat > reach:
                lat *= reach / n_lat
                n_lat = reach
            vert = np.sign(e[2]) * min(abs(e[2]), math.sqrt(max(reach**2 - n_lat**2, 0.0)))
            self.tcp = p + lat + np.array([0.0, 0.0, vert])
        v = (self.tcp - self.tcp_prev) / self.dt
        self.tcp_prev = self.tcp.copy()
        w = self.r.render(self.tcp, EYE, v, self.dt)
        self.yielded = w is not None and float(np.linalg.norm(w[:3])) > self.t.yield_force
        if self.yielded:  # the shaft rubs a wall (or the burr is wedged): a trainee eases off
            self.aim = self.r.proxy.copy()
        return w

    def hold(self, goal: np.ndarray, seconds: float) -> None:
        for _ in range(int(round(seconds / self.dt))):
            self.step(goal)


def _caries_centres(renderer: Renderer) -> np.ndarray:
    t = renderer.tooth
    ijk = np.argwhere(t.labels == CARIES)
    return t.volume.origin + ijk * t.volume.spacing


def _move_to(hand: ScriptedHand, goal: np.ndarray, tol: float = 2e-5, timeout: float = 5.0):
    """Step until the burr (proxy) is within ``tol`` of ``goal`` or ``timeout`` s passed;
    returns True when it got there."""
    t0 = hand.r.tooth.time
    while hand.r.tooth.time - t0 < timeout:
        hand.step(goal)
        if hand.yielded:
            return False
        if float(np.linalg.norm(hand.r.proxy - goal)) <= tol:
            return True
    return False


def prepare_cavity(hand: ScriptedHand, log=None) -> None:
    """Outline and depth from the lesion: one vertical cut per column of a grid (pitch 0.6 r)
    over the caries' footprint, each down to where the burr's bottom reaches the deepest
    caries under it, centre column first and outwards. Between columns the burr travels
    clear above the crown, so the straight shaft never meets an overhang."""
    r, tr = hand.r, hand.t
    tooth = r.tooth
    rb = r.tool.burr_radius
    h = tooth.volume.spacing
    caries = _caries_centres(r)
    if len(caries) == 0:
        return
    z_safe = tooth.volume.origin[2] + tooth.volume.shape[2] * h + rb + 0.001
    pitch = 0.6 * rb
    centre = caries[:, :2].mean(axis=0)
    lo, hi = caries[:, :2].min(axis=0), caries[:, :2].max(axis=0)
    xs = centre[0] + pitch * np.arange(np.floor((lo[0] - centre[0]) / pitch),
                                       np.ceil((hi[0] - centre[0]) / pitch) + 1)  # fmt: skip
    ys = centre[1] + pitch * np.arange(np.floor((lo[1] - centre[1]) / pitch),
                                       np.ceil((hi[1] - centre[1]) / pitch) + 1)  # fmt: skip
    columns = []
    for x in xs:
        for y in ys:
            near = np.hypot(caries[:, 0] - x, caries[:, 1] - y) <= 0.5 * pitch + h
            if np.any(near):
                # the burr's sphere reaches z_low at the column's axis: centre at z_low + r
                columns.append((np.hypot(x - centre[0], y - centre[1]), x, y,
                                caries[near, 2].min() + rb))  # fmt: skip
    columns.sort()
    hand.hold(np.array([columns[0][1], columns[0][2], z_safe]), 0.5)
    tooth.set_drill(True, tr.burr_speed)
    for n, (_, x, y, z) in enumerate(columns):
        if tooth.time > tr.time_limit:
            break
        left = _caries_centres(r)
        if not np.any(np.hypot(left[:, 0] - x, left[:, 1] - y) <= 0.5 * pitch + h):
            continue  # an earlier cut took this column's caries
        for _ in range(3):  # straight up, even if the hand had to ease off on the way
            if _move_to(hand, np.array([hand.r.proxy[0], hand.r.proxy[1], z_safe]), tol=2e-4):
                break
        _move_to(hand, np.array([x, y, z_safe]), tol=2e-4)
        if not _move_to(hand, np.array([x, y, z]), timeout=tr.target_timeout * 8):
            # deflected (the burr slid down a cusp and the shaft met the wall, or stuck):
            # back out along the shaft before the next column
            _move_to(hand, hand.r.proxy + np.array([0.0, 0.0, 0.3e-3]), tol=2e-4, timeout=0.5)
        if log and n % 10 == 0:
            share = drilling_score(tooth)['caries_removed_share']
            log(f'  t = {tooth.time:5.1f} s: column {n + 1}/{len(columns)}, caries removed '
                f'{share:.0%}')  # fmt: skip
    _move_to(hand, np.array([hand.r.proxy[0], hand.r.proxy[1], z_safe]), tol=2e-4)
    tooth.set_drill(False)


def chase_remaining_caries(hand: ScriptedHand, seconds: float = 20.0) -> None:
    """Clean-up: aim at the remaining caries voxels nearest the burr one at a time; a target
    the burr cannot reach in ``target_timeout`` or that makes the hand yield is left."""
    r, tr = hand.r, hand.t
    tooth = r.tooth
    h = tooth.volume.spacing
    given_up: set[tuple] = set()
    tooth.set_drill(True, tr.burr_speed)
    t_end = tooth.time + seconds
    while tooth.time < t_end:
        caries = _caries_centres(r)
        if len(caries) == 0:
            break
        keys = np.rint((caries - tooth.volume.origin) / h).astype(int)
        ok = np.array([tuple(k) not in given_up for k in keys])
        if not np.any(ok):
            break
        caries, keys = caries[ok], keys[ok]
        i = int(np.argmin(np.linalg.norm(caries - r.proxy, axis=1)))
        target, key = caries[i], tuple(keys[i])
        t0 = tooth.time
        while tooth.time - t0 < tr.target_timeout and tooth.labels[key] != 0:
            hand.step(target)
            if hand.yielded:
                break
        if tooth.labels[key] != 0:
            given_up.add(key)
            hand.hold(r.proxy + np.array([0.0, 0.0, 2e-4]), 0.02)
    tooth.set_drill(False)


def drill_down_until_exposure(hand: ScriptedHand, seconds: float = 30.0) -> None:
    """Keep the drill on and push straight down from where the burr is."""
    r = hand.r
    r.tooth.set_drill(True, hand.t.burr_speed)
    goal = r.proxy.copy()
    goal[2] -= 0.02
    t0 = r.tooth.time
    while r.tooth.time - t0 < seconds and not r.tooth.pulp_exposed:
        hand.step(goal)
    hand.hold(r.proxy + np.array([0.0, 0.0, 0.0005]), 0.2)  # stop pushing after the drop-in
    r.tooth.set_drill(False)


def _score(r: Renderer, kind: str, tr: Trainee, burr_radius: float) -> dict:
    score = drilling_score(r.tooth)
    score['session'] = kind
    score['burr_radius_m'] = burr_radius
    score['push_force_n'] = tr.push_force
    score['burr_speed_rpm'] = tr.burr_speed / RPM
    return score


def run_sessions(scene: str = 'drill_tooth', trainee: Trainee | None = None,
                 burr_radius: float = 0.0005, log=None, on_class_1=None):  # fmt: skip
    """Both scripted sessions on one tooth: the class I cavity (scored, then
    ``on_class_1(renderer, score)``), then the too-deep drilling that continues from it.
    Returns ``(renderer, {'class_1': score, 'too_deep': score})``."""
    tr = trainee if trainee is not None else Trainee()
    tool = Tool(burr_radius=burr_radius, shaft_radius=0.6 * burr_radius)
    r = Renderer(resolve_scene(scene), tool)
    if r.tooth is None:
        raise ValueError(f'scene {scene!r} has no voxel tooth')
    hand = ScriptedHand(r, tr)
    hand.hold(HOME, 0.01)
    prepare_cavity(hand, log)
    chase_remaining_caries(hand)
    hand.hold(r.proxy + np.array([0.0, 0.0, 0.004]), 0.5)  # lift off
    scores = {'class_1': _score(r, 'class_1', tr, burr_radius)}
    if on_class_1 is not None:
        on_class_1(r, scores['class_1'])
    drill_down_until_exposure(hand)
    hand.hold(r.proxy + np.array([0.0, 0.0, 0.004]), 0.5)
    scores['too_deep'] = _score(r, 'too_deep', tr, burr_radius)
    return r, scores


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='results/drilling', help='output folder')
    ap.add_argument('--scene', default='drill_tooth')
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print('drilling session: class I cavity, then too deep ...', flush=True)

    def picture(r, score):
        plot_cavity(r.tooth, out / 'cavity_class_1.png', title=f'class_1: {_summary(score)}')
        print(f'  class_1: {_summary(score)}', flush=True)

    r, scores = run_sessions(args.scene, log=lambda s: print(s, flush=True), on_class_1=picture)
    deep = _summary(scores['too_deep'])
    plot_cavity(r.tooth, out / 'cavity_too_deep.png', title=f'too_deep: {deep}')
    print(f'  too_deep: {deep}', flush=True)
    (out / 'metrics.json').write_text(json.dumps(scores, indent=2, sort_keys=True) + '\n')
    print(f'{out / "metrics.json"}, {out}/cavity_*.png')
    problems = session_problems(scores)
    for p in problems:
        print(f'drilling session FAILED: {p}', file=sys.stderr, flush=True)
    return 1 if problems else 0


CARIES_REMOVED_SHARE = 0.95  # the class I cavity has removed the caries (tests: the same)


def session_problems(scores: dict) -> list[str]:
    """What the two sessions failed to show (empty: the class I cavity removed the caries
    without exposing the pulp, and drilling on reported the exposure)."""
    c1, deep = scores['class_1'], scores['too_deep']
    problems = []
    share = c1['caries_removed_share']
    if not share >= CARIES_REMOVED_SHARE:  # also NaN (no caries in the volume)
        problems.append(f'class_1 removed {share:.0%} of the caries '
                        f'(< {CARIES_REMOVED_SHARE:.0%})')
    if c1['pulp_exposed']:
        problems.append(f'class_1 exposed the pulp at {c1["pulp_exposure_time_s"]:.1f} s')
    if not deep['pulp_exposed']:
        problems.append('too_deep did not reach (or did not report) the pulp')
    return problems


def _summary(s: dict) -> str:
    exposure = (f'pulp EXPOSED at {s["pulp_exposure_time_s"]:.1f} s' if s['pulp_exposed']
                else 'pulp not exposed')  # fmt: skip
    share = s['caries_removed_share']
    return (f'caries removed {share:.0%}, healthy removed {s["healthy_removed_mm3"]:.1f} mm3, '
            f'{exposure}, peak force {s["peak_force_n"]:.2f} N, {s["time_s"]:.1f} s'
            if not math.isnan(share) else exposure)  # fmt: skip


if __name__ == '__main__':
    sys.exit(main())
