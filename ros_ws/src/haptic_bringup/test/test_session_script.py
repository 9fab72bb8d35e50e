"""The session's shipped script (config/user_session.yaml) is the paper's experiment."""

from pathlib import Path

import numpy as np
import pytest

from haptic_model.user import IntendedMotion

SCRIPT = Path(__file__).resolve().parents[1] / 'config' / 'user_session.yaml'
HOME = np.array([0.0, 0.0, 0.20881468525362276])
WALL_Z = 0.19881468525362276  # the wall scene's surface, 10 mm below the home TCP


def test_session_config_is_the_paper_experiment():
    m = IntendedMotion.from_yaml(SCRIPT, HOME)
    times = np.arange(0.0, m.duration + 1.0, 0.01)
    states = [m.intended_state(t) for t in times]
    z = np.array([s.position[2] for s in states])
    assert z.min() == pytest.approx(WALL_Z)  # pushes with Factive, target on the surface
    pos = np.array([s.position for s in states]) - HOME
    assert np.abs(pos[:, :2]).max() <= 0.030 and np.abs(pos[:, 2]).max() <= 0.040
    fz = np.array([s.active_force[2] for s in states])
    assert fz.min() < 0.0
    assert states[-1].grip == 0.0 and states[0].grip == 1.0
