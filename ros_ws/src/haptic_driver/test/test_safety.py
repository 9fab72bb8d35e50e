"""Unit tests of haptic_driver.safety (ROS-free)."""

import math
import threading

import numpy as np
import pytest

from haptic_driver.safety import (
    REJECTION_REASONS,
    CommandGate,
    CommandValidator,
    CurrentWatchdog,
    clamp_currents,
    validate_command,
)

LEGS = tuple(f'leg_{i + 1}' for i in range(6))
TIMEOUT = 0.010
FADE = 0.005


def _validate(names=LEGS, efforts=(0.5,) * 6, stamp=1.0, sample=1.0, **kwargs):
    return validate_command(names, efforts, stamp, sample, command_timeout_s=TIMEOUT,
                            leg_names=LEGS, **kwargs)


def test_valid_command_accepted_in_leg_order():
    result = _validate(efforts=[1, 2, 3, 4, 5, 6])
    assert result.accepted and result.reason is None
    np.testing.assert_array_equal(result.currents_a, [1, 2, 3, 4, 5, 6])


def test_unnamed_command_taken_in_leg_order():
    result = _validate(names=[], efforts=[1, 2, 3, 4, 5, 6])
    assert result.accepted
    np.testing.assert_array_equal(result.currents_a, [1, 2, 3, 4, 5, 6])


def test_permuted_names_are_reordered():
    names = ['leg_6', 'leg_5', 'leg_4', 'leg_3', 'leg_2', 'leg_1']
    result = _validate(names=names, efforts=[6, 5, 4, 3, 2, 1])
    assert result.accepted
    np.testing.assert_array_equal(result.currents_a, [1, 2, 3, 4, 5, 6])


@pytest.mark.parametrize(
    ('kwargs', 'reason'),
    [
        ({'efforts': [0.0] * 5}, 'wrong_length'),
        ({'efforts': [0.0] * 7}, 'wrong_length'),
        ({'efforts': []}, 'wrong_length'),
        ({'names': ['leg_1'] * 6}, 'bad_names'),
        ({'names': LEGS[:5]}, 'bad_names'),
        ({'names': ('a', 'b', 'c', 'd', 'e', 'f')}, 'bad_names'),
        ({'efforts': [0, 0, math.nan, 0, 0, 0]}, 'non_finite'),
        ({'efforts': [0, 0, 0, 0, 0, math.inf]}, 'non_finite'),
        ({'efforts': [-math.inf, 0, 0, 0, 0, 0]}, 'non_finite'),
        ({'stamp': None}, 'bad_stamp'),  # no valid time (the node's reading of the stamp)
        ({'stamp': 1.001}, 'future'),
        ({'sample': None}, 'future'),
        ({'stamp': 1.0 - TIMEOUT - 1e-6}, 'stale'),
        ({'stamp': 0.999, 'last_accepted_stamp_s': 0.9995}, 'out_of_order'),
        ({'stamp': 0.999, 'exact_stamp': True}, 'not_current_step'),
    ],
)
def test_rejections(kwargs, reason):
    result = _validate(**kwargs)
    assert not result.accepted
    assert result.reason == reason
    assert result.reason in REJECTION_REASONS
    assert result.currents_a is None


def test_stamp_at_timeout_edge_is_accepted():
    assert _validate(stamp=1.0 - TIMEOUT / 2).accepted
    assert _validate(stamp=0.5, sample=0.5 + TIMEOUT).accepted


def test_exact_stamp_accepts_the_current_step():
    assert _validate(stamp=1.0, sample=1.0, exact_stamp=True).accepted


def test_clamp_counts_values():
    out, n = clamp_currents(np.array([9.0, -9.0, 8.0, -8.0, 0.1, 100.0]), 8.0)
    np.testing.assert_array_equal(out, [8.0, -8.0, 8.0, -8.0, 0.1, 8.0])
    assert n == 3
    out, n = clamp_currents(np.zeros(6), 8.0)
    assert n == 0 and not np.any(out)


def test_validator_counts_by_reason_and_clamps():
    v = CommandValidator(LEGS, TIMEOUT, max_current_a=2.0)
    assert v.check(LEGS, [1.0] * 6, 1.0, 1.0).accepted
    res = v.check(LEGS, [3.0, 0, 0, 0, -5.0, 0], 1.0, 1.0)
    np.testing.assert_array_equal(res.currents_a, [2.0, 0, 0, 0, -2.0, 0])
    assert not v.check(LEGS, [math.nan] * 6, 1.0, 1.0).accepted
    assert not v.check(LEGS, [1.0] * 3, 1.0, 1.0).accepted
    assert not v.check(LEGS, [1.0] * 6, 2.0, 1.0).accepted
    assert not v.check(LEGS, [1.0] * 6, 0.5, 1.0).accepted
    assert not v.check(LEGS, [1.0] * 6, 0.999, 1.0).accepted  # older than the last accepted
    stats = v.statistics()
    assert stats['commands_accepted'] == 2
    assert stats['commands_rejected'] == 5
    assert stats['commands_rejected.non_finite'] == 1
    assert stats['commands_rejected.wrong_length'] == 1
    assert stats['commands_rejected.future'] == 1
    assert stats['commands_rejected.stale'] == 1
    assert stats['commands_rejected.out_of_order'] == 1
    assert stats['commands_clamped'] == 1
    assert stats['values_clamped'] == 2


def test_validator_argument_checks():
    with pytest.raises(ValueError):
        CommandValidator(LEGS, 0.0, 8.0)
    with pytest.raises(ValueError):
        CommandValidator(LEGS, 0.01, math.nan)


def test_watchdog_idle_until_first_command():
    w = CurrentWatchdog(6, TIMEOUT, FADE)
    assert not np.any(w.output(0.0))
    assert w.state == 'idle' and w.trips == 0


def test_watchdog_passes_fresh_command_then_fades_linearly_and_stays_zero():
    w = CurrentWatchdog(6, TIMEOUT, FADE)
    cmd = np.array([4.0, -4.0, 2.0, 0.0, 1.0, -1.0])
    w.command(cmd, 1.0)
    np.testing.assert_array_equal(w.output(1.0), cmd)
    np.testing.assert_array_equal(w.output(1.0 + TIMEOUT), cmd)
    assert w.state == 'ok' and w.trips == 0
    # Trip: the fade starts at stamp + timeout.
    half = w.output(1.0 + TIMEOUT + FADE / 2)
    assert w.state == 'fading' and w.trips == 1
    np.testing.assert_allclose(half, cmd / 2, atol=1e-9)
    quarter = w.output(1.0 + TIMEOUT + 0.75 * FADE)
    np.testing.assert_allclose(quarter, cmd / 4, atol=1e-9)
    assert not np.any(w.output(1.0 + TIMEOUT + FADE))
    assert w.state == 'zero'
    for t in np.linspace(1.02, 2.0, 50):
        assert not np.any(w.output(t))
    assert w.trips == 1  # one episode, one trip


def test_watchdog_fade_is_monotonic_at_1khz():
    w = CurrentWatchdog(6, TIMEOUT, FADE)
    w.command(np.full(6, 8.0), 0.0)
    previous = 8.0
    for k in range(1, 30):
        value = w.output(k * 0.001)[0]
        assert value <= previous + 1e-12
        previous = value
        if k * 0.001 >= TIMEOUT + FADE - 1e-12:
            assert value == 0.0


def test_watchdog_resumes_immediately_and_counts_new_episode():
    w = CurrentWatchdog(6, TIMEOUT, FADE)
    w.command(np.ones(6), 0.0)
    w.output(0.5)
    assert w.trips == 1 and w.state == 'zero'
    w.command(np.full(6, 2.0), 0.5)
    np.testing.assert_array_equal(w.output(0.5005), np.full(6, 2.0))
    assert w.state == 'ok'
    w.output(1.0)
    assert w.trips == 2


def test_watchdog_without_fade_drops_to_zero():
    w = CurrentWatchdog(6, TIMEOUT, 0.0)
    w.command(np.ones(6), 0.0)
    assert not np.any(w.output(TIMEOUT + 1e-6))


def test_watchdog_reset_forgets_command():
    w = CurrentWatchdog(6, TIMEOUT, FADE)
    w.command(np.ones(6), 0.0)
    w.reset()
    assert not np.any(w.output(0.001))
    assert w.state == 'idle'


def test_gate_pairs_validator_and_watchdog():
    gate = CommandGate(LEGS, TIMEOUT, FADE, 8.0)
    assert not gate.submit(LEGS, [1.0] * 6, 0.001).accepted  # no sample yet: future
    gate.set_sample_stamp(0.001)
    assert gate.submit(LEGS, [1.0] * 6, 0.001).accepted
    assert gate.answered(0.001)
    np.testing.assert_array_equal(gate.setpoints(0.002), np.ones(6))
    # A rejected command does not replace the applied one.
    gate.set_sample_stamp(0.002)
    assert not gate.submit(LEGS, [math.nan] * 6, 0.002).accepted
    assert gate.answered(0.002)  # but it answers the step (lockstep advances)
    np.testing.assert_array_equal(gate.setpoints(0.003), np.ones(6))
    assert not np.any(gate.setpoints(0.1))
    stats = gate.statistics()
    assert stats['watchdog_trips'] == 1
    assert stats['commands_rejected.non_finite'] == 1
    assert stats['commands_rejected.future'] == 1


def test_gate_is_thread_safe():
    gate = CommandGate(LEGS, 1.0, FADE, 8.0)
    gate.set_sample_stamp(0.0)

    def submit():
        for _ in range(2000):
            gate.submit(LEGS, [1.0] * 6, 0.0)

    threads = [threading.Thread(target=submit) for _ in range(4)]
    for t in threads:
        t.start()
    for _ in range(2000):
        gate.setpoints(0.0)
    for t in threads:
        t.join()
    assert gate.statistics()['commands_accepted'] == 8000


def test_gate_remembers_when_the_answer_arrived_and_counts_malformed():
    gate = CommandGate(LEGS, TIMEOUT, FADE, 8.0)
    gate.set_sample_stamp(0.001)
    assert gate.answer_received(0.001) is None
    gate.submit(LEGS, [1.0] * 6, 0.001, received_s=0.0013)
    assert gate.answer_received(0.001) == 0.0013
    assert gate.answer_received(0.002) is None  # answers only its own sample
    gate.reject_malformed()
    stats = gate.statistics()
    assert stats['commands_rejected.malformed'] == 1 and stats['commands_rejected'] == 1


# -- stamp policy: commands stamped with the client's own clock (issue 16) ------------------

SKEW = 0.002


def test_client_clock_stamp_accepted_up_to_arrival_plus_skew():
    # sample at 1.0, command stamped by the client at 1.0004, arriving at 1.0005
    assert _validate(stamp=1.0004, received_s=1.0005, clock_skew_s=SKEW).accepted
    # a client clock ahead of the local one by less than the tolerance
    assert _validate(stamp=1.0005 + 0.0019, received_s=1.0005, clock_skew_s=SKEW).accepted
    ahead = _validate(stamp=1.0005 + 0.0021, received_s=1.0005, clock_skew_s=SKEW)
    assert ahead.reason == 'future'
    # behind, but within the command timeout of the newest sample
    assert _validate(stamp=1.0 - 0.9 * TIMEOUT, received_s=1.0005, clock_skew_s=SKEW).accepted
    assert _validate(stamp=1.0 - 1.1 * TIMEOUT, received_s=1.0005,
                     clock_skew_s=SKEW).reason == 'stale'


def test_lockstep_keeps_exact_matching_whatever_the_arrival_time():
    kwargs = {'exact_stamp': True, 'received_s': 5.0, 'clock_skew_s': SKEW}
    assert _validate(stamp=1.0, **kwargs).accepted
    assert _validate(stamp=1.0005, **kwargs).reason == 'future'
    assert _validate(stamp=0.9995, **kwargs).reason == 'not_current_step'


def test_gate_client_stamped_command_answers_the_newest_sample():
    gate = CommandGate(LEGS, TIMEOUT, FADE, 8.0, clock_skew_s=SKEW)
    gate.set_sample_stamp(1.0)
    result = gate.submit(LEGS, [1.0] * 6, 1.0003, received_s=1.0004)
    assert result.accepted
    assert gate.answered(1.0) and gate.answer_received(1.0) == 1.0004
    stats = gate.statistics()
    assert stats['commands_client_stamped'] == 1 and stats['commands_rejected'] == 0
    # A matching stamp is an exact answer, not counted as client-stamped.
    gate.set_sample_stamp(1.001)
    assert gate.submit(LEGS, [1.0] * 6, 1.001, received_s=1.0012).accepted
    assert gate.statistics()['commands_client_stamped'] == 1


def test_gate_times_a_command_from_its_arrival_when_the_client_clock_runs_ahead():
    gate = CommandGate(LEGS, TIMEOUT, FADE, 8.0, clock_skew_s=SKEW)
    gate.set_sample_stamp(1.0)
    assert gate.submit(LEGS, [1.0] * 6, 1.0015, received_s=1.0).accepted  # 1.5 ms ahead
    np.testing.assert_array_equal(gate.setpoints(1.0 + TIMEOUT), np.ones(6))
    # expired TIMEOUT after its arrival, not after its (later) stamp
    assert np.all(gate.setpoints(1.0 + TIMEOUT + 0.0012) < 1.0)


def test_client_stamping_every_sample_with_its_clock_is_never_rejected():
    """A 1 kHz client answering each sample 0.1-0.9 ms after it with now(): 0 rejections,
    no watchdog trip (the case of issue 16: 44 % were rejected as future)."""
    rng = np.random.default_rng(4)
    gate = CommandGate(LEGS, TIMEOUT, FADE, 8.0, clock_skew_s=SKEW)
    for k in range(2000):
        t = 100.0 + k * 1e-3
        gate.set_sample_stamp(t)
        gate.setpoints(t)
        delay = rng.uniform(1e-4, 9e-4)
        gate.submit(LEGS, [0.5] * 6, t + delay, received_s=t + delay + 2e-5)
    stats = gate.statistics()
    assert stats['commands_rejected'] == 0 and stats['watchdog_trips'] == 0


# -- engagement: ramped in, never a step (issue 13) -----------------------------------------

RAMP = 0.1


def _run(w, cmd, times, fresh_until=None):
    out = []
    for t in times:
        if fresh_until is None or t <= fresh_until:
            w.command(cmd, t)
        out.append(w.output(t)[0])
    return np.array(out)


def test_watchdog_ramps_the_first_command_in_at_the_ramp_rate():
    w = CurrentWatchdog(6, TIMEOUT, FADE, RAMP)
    times = np.arange(0, 0.2, 0.001)
    out = _run(w, np.full(6, 5.0), times)
    assert out[0] == 0.0  # nothing at once
    steps = np.diff(out)
    assert steps.max() <= 5.0 * 0.001 / RAMP + 1e-9  # 0.05 A per 1 ms
    assert np.all(steps >= -1e-12)
    assert out[-1] == 5.0 and w.engagement == 'engaged'
    assert w.engagements == 1


def test_watchdog_ramps_in_again_after_a_trip_and_resumes_from_the_fade():
    w = CurrentWatchdog(6, TIMEOUT, 0.05, RAMP)
    cmd = np.full(6, 4.0)
    _run(w, cmd, np.arange(0, 0.2, 0.001))  # engaged
    assert w.engagement == 'engaged'
    # silence: trip after TIMEOUT, fade over 50 ms; commands come back half-way through it
    t_silent = np.arange(0.201, 0.236, 0.001)
    faded = _run(w, cmd, t_silent, fresh_until=0.2)
    assert w.engagement == 'fading' and w.trips == 1
    assert 0.0 < faded[-1] < 4.0
    back = _run(w, cmd, np.arange(0.236, 0.4, 0.001))
    assert back[0] >= faded[-1] - 1e-9  # resumes from where the fade was, no drop ...
    assert back[0] - faded[-1] <= 4.0 * 0.001 / RAMP + 1e-9  # ... and no jump
    assert np.all(np.diff(back) <= 4.0 * 0.001 / RAMP + 1e-9)
    assert w.engagement == 'engaged' and w.engagements == 2


def test_watchdog_after_a_complete_fade_starts_from_zero():
    w = CurrentWatchdog(6, TIMEOUT, FADE, RAMP)
    cmd = np.full(6, 4.0)
    _run(w, cmd, np.arange(0, 0.2, 0.001))
    _run(w, cmd, np.arange(0.201, 0.3, 0.001), fresh_until=0.2)
    assert w.engagement == 'disengaged' and w.state == 'zero'
    again = _run(w, cmd, np.arange(0.3, 0.31, 0.001))
    assert again[0] <= 4.0 * 0.001 / RAMP + 1e-9
    assert w.engagement == 'engaging'


MAX_STEP = 0.002  # the driver's: two 1 ms periods


@pytest.mark.parametrize('last_command_s', [0.2, 1.0])  # trips before / during the stall
def test_a_stalled_loop_resumes_the_fade_where_it_was(last_command_s):
    """0.5-2 s without an output (a publish blocked by the middleware): the fade goes on
    from where it was, at most MAX_STEP per output, instead of ending at once."""
    fade = 0.05
    w = CurrentWatchdog(6, TIMEOUT, fade, RAMP, max_step_s=MAX_STEP)
    cmd = np.full(6, 4.0)
    before = _run(w, cmd, np.arange(0, 0.216, 0.001), fresh_until=min(last_command_s, 0.215))
    after = _run(w, cmd, 1.2 + np.arange(0, 0.1, 0.001), fresh_until=last_command_s)
    out = np.concatenate([before, after])
    largest = 4.0 * MAX_STEP / fade + 1e-9  # 0.16 A
    assert np.all(np.abs(np.diff(out)) <= largest), np.abs(np.diff(out)).max()
    assert after[0] > 3.0  # not ended by the stall's length
    assert after[-1] == 0.0 and w.state == 'zero' and w.trips == 1
    # without the bound the stall ends the fade in one output: what this guards against
    w = CurrentWatchdog(6, TIMEOUT, fade, RAMP)
    _run(w, cmd, np.arange(0, 0.216, 0.001), fresh_until=min(last_command_s, 0.215))
    assert _run(w, cmd, [1.2], fresh_until=last_command_s)[0] == 0.0


def test_a_stalled_loop_resumes_the_ramp_where_it_was():
    w = CurrentWatchdog(6, TIMEOUT, FADE, RAMP, max_step_s=MAX_STEP)
    cmd = np.full(6, 5.0)
    ramping = _run(w, cmd, np.arange(0, 0.02, 0.001))
    stalled = _run(w, cmd, [0.8, 0.801])
    assert w.engagement == 'engaging'
    assert stalled[0] - ramping[-1] <= 5.0 * MAX_STEP / RAMP + 1e-9
    assert stalled[0] < 2.0


def test_watchdog_refuses_a_max_step_that_is_not_positive():
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match='max_step_s'):
            CurrentWatchdog(6, TIMEOUT, FADE, RAMP, max_step_s=bad)


@pytest.mark.parametrize('values', [
    [0.5, -1.9, 2.0, -2.0, 0.0, 1.0],       # at the limit: nothing clamped
    [math.nan, 3.0, 0.0, 0.0, 0.0, 0.0],    # NaN first, then one over
    [1.0, math.nan, -3.0, 2.5, 0.0, 0.0],   # NaN between values over the limit
    [1.0, math.nan, 0.0, 0.0, 0.0, 0.0],    # NaN and nothing over
    [-7.0, 7.0, 2.0000001, 0.0, 0.0, 0.0],
])
def test_clamp_currents_counts_exactly_what_numpy_counts(values):
    # the plain-float fast path must agree with the element-wise definition, NaN included
    clamped, n = clamp_currents(np.array(values), 2.0)
    reference = np.asarray(values)
    assert n == int(np.count_nonzero(np.abs(reference) > 2.0))
    np.testing.assert_array_equal(clamped, np.where(np.abs(reference) > 2.0,
                                                    np.clip(reference, -2.0, 2.0), reference))


def test_leg_names_as_an_equal_list_validate_like_the_legs_themselves():
    # the reader's fast path passes the validator's own tuple; any equal sequence of names
    # takes the checked path and gives the same result
    legs = tuple(f'leg_{i + 1}' for i in range(6))
    efforts = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    same = validate_command(legs, efforts, 1.0, 1.0, command_timeout_s=0.01, leg_names=legs)
    listed = validate_command(list(legs), efforts, 1.0, 1.0, command_timeout_s=0.01,
                              leg_names=legs)
    assert same.accepted and listed.accepted
    np.testing.assert_array_equal(same.currents_a, listed.currents_a)
    bad = validate_command(legs, [0.0, math.inf, 0, 0, 0, 0], 1.0, 1.0,
                           command_timeout_s=0.01, leg_names=legs)
    assert bad.reason == 'non_finite'
