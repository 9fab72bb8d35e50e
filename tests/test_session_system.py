"""The whole graph as separate processes, in lockstep: the paper's experiment, shortened.

Runs ``python -m haptic_bringup.session`` (installed driver_node, control_node,
virtual_env_node and recorder_node), then checks the recorded bags and the report's metrics:
every topic is there with one message per device step and no drops, the paper's ordering
holds for transparency, and the free-space analysis measures the plant: open loop's apparent
mass is the shipped (mismatched) plant's Cartesian mass, computed from its own model.
"""

import json
from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from haptic_tools import bag_io

pytestmark = pytest.mark.system

HERE = Path(__file__).resolve().parent
DURATION_S = 7.0
STEPS = int(DURATION_S * 1000)
STRATEGIES = ('open_loop', 'gravity_compensation', 'computed_torque', 'computed_torque_pi')
EVERY_STEP = ('leg_states', 'current_command', 'measured_cp', 'measured_cv', 'measured_cf',
              'sim/interaction_wrench', 'sim/true_pose')


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp('session')
    result = subprocess.run(
        [sys.executable, '-m', 'haptic_bringup.session', '--out', str(out),
         '--user-script', str(HERE / 'data' / 'short_session.yaml'),
         '--duration', str(DURATION_S), '--run-timeout', '300'],
        capture_output=True, text=True, timeout=1200,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return out, result.stdout


def test_progress_is_shown(session):
    _, stdout = session
    for strategy in STRATEGIES:
        assert f'[{strategy:<18}] done' in stdout
    assert 'device time' in stdout


@pytest.mark.parametrize('strategy', STRATEGIES)
def test_bag_has_every_topic_once_per_step(session, strategy):
    out, _ = session
    bag = out / 'bags' / strategy
    meta = bag_io.read_metadata(bag)
    assert meta['storage_identifier'] == 'mcap'
    counts = {t['topic_metadata']['name'].lstrip('/'): t['message_count']
              for t in meta['topics_with_message_count']}
    summary = yaml.safe_load((bag / 'recording_summary.yaml').read_text())
    # One message per device step, each either in the bag or counted as dropped by the
    # recorder. The driver re-publishes a step nobody answered yet (the start of a lockstep
    # run) and every node answers what it receives: the same stamp again, not a new step.
    for topic in EVERY_STEP:
        stamps = [bag_io.header_stamp_ns(raw)
                  for _, _, _, raw in bag_io.iter_raw(bag, ['/' + topic])]
        dropped = summary['topics']['/' + topic]['drops']
        # Exact in most runs; a loaded 2-core machine has lost a few steps to discovery or
        # transport (0.2 %-5 % seen before the fixes), hence the 1 % margins.
        assert len(set(stamps)) + dropped >= 0.99 * STEPS, (topic, dropped, len(set(stamps)))
        assert len(set(stamps)) <= STEPS
        assert counts[topic] <= 1.01 * STEPS, (topic, counts)
    # virtual_env answers every pose (lockstep: its subscription keeps 1000, not the newest
    # 10; with 10 a loaded machine made it skip up to 7 %). Diagnostics ~1 Hz.
    assert counts['servo_cf'] >= 0.98 * STEPS
    assert counts['diagnostics'] >= 1
    # Keeping up: seen 0 drops in most runs, at most 7 of 6000 on one topic under load.
    assert summary['drops_total'] <= 0.01 * STEPS * len(EVERY_STEP)
    assert bag_io.session_info(bag)['strategy'] == strategy
    # Plain rosbags (no project code) reads every message of every topic.
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        read = sum(1 for conn, _, raw in reader.messages()
                   if reader.deserialize(raw, conn.msgtype) is not None)
    assert read == sum(counts.values())


def test_paper_ordering(session):
    out, _ = session
    metrics = json.loads((out / 'metrics.json').read_text())['strategies']
    free = {s: metrics[s]['free_space_felt_force_rms'] for s in STRATEGIES}
    # Transparency: the user carries the device in open loop; feed-forward removes most of it.
    assert free['open_loop'] > 5 * free['computed_torque']
    # Gravity compensation takes the weight away, not the friction: between the two.
    assert free['open_loop'] > 2 * free['gravity_compensation'] > 2 * free['computed_torque']
    # With the identified calibration (config/calibration.yaml) the amplifiers' gain and the
    # sensors' zero are known, which is what the PI loop used to correct in free space: the
    # two end close (in-process on this script: 0.55 vs 0.57 N). PI must not be much worse.
    assert free['computed_torque_pi'] < 1.2 * free['computed_torque']
    contact = {s: metrics[s]['contact_force_error_rms'] for s in STRATEGIES}
    assert contact['open_loop'] > max(contact['computed_torque'], contact['computed_torque_pi'])
    assert all(metrics[s]['stable'] is not None for s in STRATEGIES)
    assert (out / 'report.md').read_text().count('![') >= 6


def test_apparent_mass_is_measured_against_the_plant(session):
    """Open loop adds no force of its own: its apparent mass along x and z must be the shipped
    (mismatched) plant's Cartesian mass at the TCP, computed from the plant's own model; the
    inertia feed-forward of computed torque takes some of it away."""
    import numpy as np

    from haptic_common.paths import package_file
    from haptic_driver.plant import plant_device
    from haptic_driver.sim_device import SimConfig
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.dynamics import cartesian_terms

    out, _ = session
    metrics = json.loads((out / 'metrics.json').read_text())['strategies']
    nominal = DeviceModel.from_yaml(default_config_path('device.yaml'))
    plant = plant_device(nominal, SimConfig.from_yaml(
        package_file('haptic_driver', 'config', 'driver.yaml')).plant)
    M = cartesian_terms(plant, plant.home_pose, np.zeros(6)).inertia  # translations: as TCP
    ol = metrics['open_loop']['apparent_mass']
    assert ol['x'] == pytest.approx(M[0, 0], rel=0.1)
    assert ol['z'] == pytest.approx(M[2, 2], rel=0.1)
    assert ol['y'] is None and 'apparent_mass.y' in metrics['open_loop']['null_reasons']
    assert metrics['computed_torque_pi']['apparent_mass']['z'] < 0.9 * ol['z']
    for s in STRATEGIES:
        m = metrics[s]
        assert set(m['apparent_mass']) == {'x', 'y', 'z'}
        assert set(m['apparent_inertia']) == {'rx', 'ry', 'rz'}
        assert m['felt_rms_by_speed'] and m['moves']
        assert m['free_space_moves'] >= 8


def test_report_reads_a_bag_without_ground_truth(session, tmp_path):
    """Strip the sim/ topics from a recorded bag: the report says what it cannot measure."""
    out, _ = session
    source = out / 'bags' / 'computed_torque_pi'
    stripped = tmp_path / 'real_device'
    with bag_io.BagWriter(stripped, 'mcap', {'strategy': 'computed_torque_pi'}) as writer:
        for topic, msgtype, stamp, raw in bag_io.iter_raw(source):
            if topic.startswith('/sim/'):
                continue
            writer.add_topic(topic, msgtype)
            writer.write_raw(topic, stamp, raw)
    from haptic_tools import report

    assert report.main(['--bag', f'computed_torque_pi={stripped}', '--out',
                        str(tmp_path / 'results')]) == 0
    metrics = json.loads((tmp_path / 'results' / 'metrics.json').read_text())
    m = metrics['strategies']['computed_torque_pi']
    assert m['free_space_felt_force_rms'] is None
    assert 'interaction_wrench' in m['null_reasons']['free_space_felt_force_rms']
    assert m['device_contact_force_error_rms'] is not None
