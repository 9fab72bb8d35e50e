"""benchmarks/bench_graph.py's figures (issue 17): the answered and rendered shares come from
the nodes' own counters, so that a recorder that lost messages (a re-send storm) is not
reported as a controller that did not answer; the bag's shares are shown beside them."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / 'benchmarks' / 'bench_graph.py'


@pytest.fixture(scope='module')
def bench():
    spec = importlib.util.spec_from_file_location('bench_graph_under_test', BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def diagnostics(t: float, **values: float) -> tuple[float, dict[str, str]]:
    return t, {key: str(value) for key, value in values.items()}


def results(bench, *, accepted: float, renders: float, bag_share: float,
            drops: int) -> dict:
    """A 10 s window of a 1 kHz driver whose counters say ``accepted`` commands and a
    virtual_env that rendered ``renders`` times, with a bag that has ``bag_share`` of both."""
    latency = {'command_latency_median_s': 3e-4, 'command_latency_p99_s': 8e-4,
               'command_latency_max_s': 1e-3, 'period_p99_abs_jitter_s': 5e-5}
    driver = bench.driver_figures(
        [diagnostics(0.0, cycles=0, commands_accepted=0, **latency),
         diagnostics(10.0, cycles=10000, commands_accepted=accepted, **latency)], 0.5, 10.0)
    window = {'cycles_in_window': 1000, 'query_time_mean_us': 50.0,
              'penetration_depth_max_in_window_m': 1e-4}
    virtual_env = bench.virtual_env_figures(
        [diagnostics(0.0, cycles=0, **window), diagnostics(10.0, cycles=renders, **window)],
        0.5, 10.0)
    return {'driver': driver, 'virtual_env': virtual_env,
            'bag': {'answered_by_controller': bag_share, 'rendered_by_virtual_env': bag_share},
            'recorder': {'topics': {'/current_command': {'drops': drops}}}}


def line(lines: list[dict], start: str) -> dict:
    return next(entry for entry in lines if entry['what'].startswith(start))


def test_a_recorder_that_lost_messages_does_not_make_the_controller_unanswered(bench):
    lines = bench.acceptance(results(bench, accepted=10000, renders=9950, bag_share=0.43,
                                     drops=5000))
    answered = line(lines, 'samples answered')
    rendered = line(lines, 'samples rendered')
    assert answered['value'] == pytest.approx(1.0) and answered['result'] == 'PASS'
    assert rendered['value'] == pytest.approx(0.995) and rendered['result'] == 'PASS'
    assert '(bag 43.00 %)' in answered['shown']
    assert line(lines, 'recorder drops')['result'] == 'FAIL'  # reported apart, not hidden


def test_too_few_answers_and_renders_fail(bench):
    lines = bench.acceptance(results(bench, accepted=9900, renders=9800, bag_share=0.99,
                                     drops=0))
    assert line(lines, 'samples answered')['result'] == 'FAIL'
    assert line(lines, 'samples rendered')['result'] == 'FAIL'
    assert line(lines, 'samples rendered')['value'] == pytest.approx(0.98)


def test_missing_counters_are_no_pass(bench):
    """No virtual_env report in the window: the line says n/a, never PASS."""
    r = results(bench, accepted=10000, renders=10000, bag_share=1.0, drops=0)
    r['virtual_env'] = {'error': 'no virtual_env diagnostics in the window'}
    assert line(bench.acceptance(r), 'samples rendered')['result'] == 'n/a'


@pytest.mark.parametrize(('part', 'whole', 'expected'), [
    (5.0, 10.0, 0.5), (10001.0, 10000.0, 1.0), (1.0, 0.0, math.nan), (math.nan, 1.0, math.nan),
])
def test_bounded_share(bench, part, whole, expected):
    value = bench.bounded_share(part, whole)
    assert value == pytest.approx(expected, nan_ok=True)


def test_the_runs_share_of_answers_above_1ms_is_summed_over_its_windows(bench):
    windows = [diagnostics(float(t), cycles=1000 * t, command_latency_samples=1000,
                           command_latency_over_1ms=over, command_latency_median_s=3e-4,
                           command_latency_p99_s=8e-4, command_latency_max_s=2e-3,
                           period_p99_abs_jitter_s=5e-5)
               for t, over in enumerate([0, 4, 30, 2])]
    driver = bench.driver_figures(windows, 0.5, 3.0)
    # the windows inside (1 s .. 3 s): 4 + 30 + 2 of 3000 answers
    assert driver['answers_over_1ms_share'] == pytest.approx(36 / 3000)
    shown = line(bench.acceptance({'driver': driver}), 'answers above 1 ms')
    assert shown['shown'] == '1.20 %' and shown['result'] == 'n/a'
