"""dds_profile: the shipped Fast DDS profile is used unless the user chose a profile or an RMW
other than Fast DDS; the file is valid for Fast DDS (a participant made with it announces
itself on the profile's period, which the node tests' graphs exercise)."""

from pathlib import Path
import xml.etree.ElementTree as ET

import pytest

from haptic_common import dds_profile
from haptic_common.paths import package_file

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def test_the_shipped_profile_is_used_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = {}
    path = dds_profile.use_shipped_profile(env)
    assert path is not None and path.is_file()
    assert env == {'FASTRTPS_DEFAULT_PROFILES_FILE': str(path)}
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    assert dds_profile.use_shipped_profile(env) == path


@pytest.mark.parametrize('env', [
    {'FASTRTPS_DEFAULT_PROFILES_FILE': '/my/profile.xml'},
    {'FASTDDS_DEFAULT_PROFILES_FILE': '/my/profile.xml'},
    {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'},
])
def test_a_users_choice_is_left_alone(env, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = dict(env)
    assert dds_profile.use_shipped_profile(env) is None
    assert env == before


def test_a_profile_in_the_working_directory_is_left_alone(tmp_path, monkeypatch):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<profiles/>')
    monkeypatch.chdir(tmp_path)
    env = {}
    assert dds_profile.use_shipped_profile(env) is None and env == {}


def test_the_profile_sets_the_announcement_period_and_is_the_default():
    root = ET.parse(package_file('haptic_common', 'config', 'fastdds_profiles.xml')).getroot()
    (participant,) = root.findall(f'{NS}participant')
    assert participant.get('is_default_profile') == 'true'
    period = participant.find(f'{NS}rtps/{NS}builtin/{NS}discovery_config/{NS}leaseAnnouncement')
    seconds = int(period.find(f'{NS}sec').text) + 1e-9 * int(period.find(f'{NS}nanosec').text)
    assert seconds == 0.5
    # nothing else changed from Fast DDS's defaults but the transports
    assert [e.tag for e in participant.iter()][1:] == [
        f'{NS}{t}' for t in ('rtps', 'userTransports', 'transport_id', 'transport_id',
                             'useBuiltinTransports', 'builtin', 'discovery_config',
                             'leaseAnnouncement', 'sec', 'nanosec')]


def test_the_profile_keeps_fast_dds_transports_with_a_larger_shared_memory_queue():
    root = ET.parse(package_file('haptic_common', 'config', 'fastdds_profiles.xml')).getroot()
    descriptors = {d.find(f'{NS}transport_id').text: d
                   for d in root.find(f'{NS}transport_descriptors')}
    used = [t.text for t in root.find(f'{NS}participant/{NS}rtps/{NS}userTransports')]
    # the builtin pair, shared memory first (Fast DDS prefers it between local processes)
    assert [descriptors[t].find(f'{NS}type').text for t in used] == ['SHM', 'UDPv4']
    shm = descriptors[used[0]]
    assert int(shm.find(f'{NS}port_queue_capacity').text) >= 8000   # 1 s of the recorder's
    assert int(shm.find(f'{NS}segment_size').text) >= 4 * 2 ** 20


def test_fast_dds_accepts_the_profile(tmp_path, ros_domain_id):
    """A process with the profile creates its participant without an XML error (Fast DDS
    logs and falls back to its defaults on a bad file)."""
    import os
    import subprocess
    import sys

    path = package_file('haptic_common', 'config', 'fastdds_profiles.xml')
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(path),
               ROS_DOMAIN_ID=str(ros_domain_id))
    code = ('import rclpy\nrclpy.init()\nn = rclpy.create_node("dds_profile_probe")\n'
            'n.destroy_node()\nrclpy.shutdown()\nprint("ok")\n')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    assert out.returncode == 0 and 'ok' in out.stdout, out.stderr
    assert 'XMLPARSER' not in out.stderr and 'Error' not in out.stderr, out.stderr
    assert Path(path).read_text().count('is_default_profile') == 1


@pytest.mark.skipif(not Path('/dev/shm').is_dir(), reason='no /dev/shm: no Fast DDS SHM here')
def test_a_participant_with_the_profile_uses_its_shared_memory_segment(tmp_path, ros_domain_id):
    """The transport descriptor is in effect: the participant's segment in /dev/shm has the
    profile's size (Fast DDS's default is 512 kB)."""
    import os
    import subprocess
    import sys

    path = package_file('haptic_common', 'config', 'fastdds_profiles.xml')
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(path),
               ROS_DOMAIN_ID=str(ros_domain_id))
    code = ('import os, time\nimport rclpy\nfrom std_msgs.msg import String\n'
            'rclpy.init()\nn = rclpy.create_node("dds_segment_probe")\n'
            'p = n.create_publisher(String, "probe", 10)\n'
            's = n.create_subscription(String, "probe", lambda m: None, 10)\n'
            'time.sleep(0.3)\np.publish(String(data="x"))\ntime.sleep(0.2)\n'
            # the segments this process maps (its own: it talks to itself only)
            'maps = {line.split()[-1] for line in open("/proc/self/maps")\n'
            '        if "/dev/shm/fastrtps_" in line and "port" not in line}\n'
            'print(max(os.path.getsize(f) for f in maps))\n'
            'n.destroy_node()\nrclpy.shutdown()\n')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) >= 4 * 2 ** 20, out.stdout
