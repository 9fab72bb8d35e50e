"""DisplayFlow: the display waits for an acknowledging client that is behind, and only then."""

import json
import math

import pytest

from haptic_frontend.flow import AckError, DisplayFlow, FlowLimits, parse_ack


def _flow(max_in_flight_s: float = 0.25, stale_after_s: float = 5.0) -> DisplayFlow:
    return DisplayFlow(FlowLimits(max_in_flight_s, stale_after_s))


def test_no_acknowledging_client_is_never_waited_for():
    flow = _flow()
    for k in range(100):
        assert flow.may_send(now_s=float(k))
        flow.sent(1000.0 + k)
    assert flow.ticks_held == 0
    assert flow.behind_s(100.0) == 0.0


def test_a_client_behind_holds_the_display_until_it_caught_up():
    flow = _flow(max_in_flight_s=0.25)
    flow.acknowledged(7, log_time_s=1000.0, now_s=0.0)
    # the bridge sends at 60 Hz, the client handles nothing meanwhile
    sent_at = 1000.0
    ticks = 0
    while flow.may_send(now_s=0.1):
        sent_at += 1 / 60
        flow.sent(sent_at)
        ticks += 1
    # it stops once the newest sent is more than 0.25 s ahead of the acknowledged
    assert ticks == 16  # 15/60 = 0.25 s is still allowed, 16/60 is not
    assert flow.behind_s(0.1) == pytest.approx(16 / 60)
    held = flow.ticks_held
    assert not flow.may_send(now_s=0.2)
    assert flow.ticks_held == held + 1
    # the client handled up to the newest: sending again
    flow.acknowledged(7, log_time_s=sent_at, now_s=0.3)
    assert flow.behind_s(0.3) == 0.0
    assert flow.may_send(now_s=0.3)


def test_the_slowest_acknowledging_client_sets_the_pace():
    flow = _flow(max_in_flight_s=0.25)
    flow.sent(1000.0)
    flow.acknowledged(1, log_time_s=1000.0, now_s=0.0)
    flow.acknowledged(2, log_time_s=999.5, now_s=0.0)
    assert flow.behind_s(0.0) == pytest.approx(0.5)
    assert not flow.may_send(0.0)
    flow.forget(2)  # it left
    assert flow.may_send(0.0)


def test_a_client_that_stopped_acknowledging_is_not_waited_for():
    flow = _flow(max_in_flight_s=0.25, stale_after_s=5.0)
    flow.sent(1000.0)
    flow.acknowledged(3, log_time_s=990.0, now_s=10.0)
    assert not flow.may_send(now_s=14.9)
    assert flow.clients(now_s=14.9) == 1
    assert flow.may_send(now_s=15.1)  # a hidden tab: its timers run once a second or less
    assert flow.clients(now_s=15.1) == 0


def test_an_older_acknowledgement_does_not_move_a_client_back():
    flow = _flow()
    flow.sent(1000.0)
    flow.acknowledged(4, log_time_s=1000.0, now_s=0.0)
    flow.acknowledged(4, log_time_s=990.0, now_s=0.1)  # overtaken on the way
    assert flow.behind_s(0.1) == 0.0


@pytest.mark.parametrize(('data', 'expected'), [
    (b'{"log_time_s": 1797509220.5}', 1797509220.5),
    (b'{"log_time_s": 0}', 0.0),
    (b'{"log_time_s": 17, "other": 1}', 17.0),
])
def test_parse_ack(data, expected):
    assert parse_ack(data) == expected


@pytest.mark.parametrize('data', [
    b'', b'\xff', b'[]', b'{}', b'{"log_time_s": "1"}', b'{"log_time_s": true}',
    b'{"log_time_s": -1}', json.dumps({'log_time_s': math.inf}).encode(),
    b'{"log_time_s": NaN}',
])
def test_parse_ack_refuses_what_is_no_acknowledgement(data):
    with pytest.raises(AckError, match='frontend/ack'):
        parse_ack(data)


@pytest.mark.parametrize('field', ['max_in_flight_s', 'stale_after_s'])
@pytest.mark.parametrize('value', [0.0, -1.0, math.nan, math.inf])
def test_limits_are_checked(field, value):
    with pytest.raises(ValueError, match=field):
        FlowLimits(**{field: value})
