"""The stability analysis' predicted limits against the simulated device (issue 11): at three
points of each plot the MuJoCo device, driven by the real controller core, is stable just
inside the predicted limit and unstable just outside it.

The plant is the shipped one without mechanical friction: the linear analysis leaves Coulomb
friction out, which on the device damps small oscillations and moves the simulated limits up
(by up to 32 % on the shipped plant, README); without it the two must agree within the 10 %
this test allows. One Z-width point on the shipped plant with its friction checks the
analysis with Coulomb friction's describing function at the kick's speed. The timing is the
lockstep graph's (command applied at once).
"""

import pytest

sv = pytest.importorskip('haptic_bringup.stability_validation')

INSIDE, OUTSIDE = 0.9, 1.1


@pytest.fixture(scope='module')
def validation():
    return sv.Validation.build('frictionless', delay_s=0.0)


@pytest.mark.parametrize('stiffness,damping', sv.SCALE_HANDS)
def test_inertia_scale_limit_on_the_simulated_device(validation, stiffness, damping):
    hand = validation.hand(stiffness, damping)
    predicted = validation.predicted_scale(hand)
    assert 0.3 < predicted < 1.5  # a limit inside the range the controller accepts
    assert validation.stable_at_scale(hand, INSIDE * predicted)
    assert not validation.stable_at_scale(hand, OUTSIDE * predicted)


@pytest.mark.parametrize('damping', sv.WALL_DAMPINGS)
def test_zwidth_limit_on_the_simulated_device(validation, damping):
    predicted = validation.predicted_wall_stiffness(damping)
    assert 2e4 < predicted < 3e5  # N/m
    assert validation.stable_on_wall(INSIDE * predicted, damping)
    assert not validation.stable_on_wall(OUTSIDE * predicted, damping)


def test_ringing_detector():
    import numpy as np

    t = np.arange(2500) * 1e-3
    decaying = 0.05 * np.exp(-t / 0.2) * np.abs(np.sin(2 * np.pi * 20 * t))
    ringing = 0.01 * np.abs(np.sin(2 * np.pi * 20 * t))
    growing = 0.001 * np.exp(t) * np.abs(np.sin(2 * np.pi * 20 * t))
    assert not sv.grows(decaying)
    assert sv.grows(ringing) and sv.grows(growing)
    assert sv.grows(np.full(2500, np.inf))
    saturated = ringing.copy()  # ran away, then a large limit cycle that happens to shrink
    saturated[1000:] = 0.8 * np.exp(-(t[1000:] - 1.0)) * np.abs(np.sin(2 * np.pi * 5 * t[1000:]))
    assert sv.grows(saturated)


def test_zwidth_with_coulomb_friction_on_the_shipped_plant():
    """On the shipped plant (Coulomb friction 0.4-0.5 N a leg, 0.6 of it cancelled in contact)
    the linear analysis is conservative; with the plant's Coulomb friction linearised at the
    kick's leg speeds (its describing function) it predicts the simulated limit within 20 %:
    stable at 0.9 of the prediction, unstable at 1.2 of it (README: 0.92-0.86 of it measured)."""
    v = sv.Validation.build('shipped', delay_s=0.0)
    damping = 30.0
    predicted = v.predicted_wall_stiffness(damping, coulomb=True)
    assert predicted > 1.1 * v.predicted_wall_stiffness(damping)
    assert v.stable_on_wall(INSIDE * predicted, damping)
    assert not v.stable_on_wall(1.2 * predicted, damping)
