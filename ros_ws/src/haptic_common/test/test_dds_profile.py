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


def _shipped_profiles() -> ET.Element:
    return ET.parse(package_file('haptic_common', 'config', 'fastdds_profiles.xml')).getroot()


def _default_profile(root: ET.Element, kind: str) -> ET.Element:
    (profile,) = root.findall(f'{NS}{kind}')
    assert profile.get('is_default_profile') == 'true'
    return profile


def _duration_s(element: ET.Element) -> float:
    return int(element.find(f'{NS}sec').text) + 1e-9 * int(element.find(f'{NS}nanosec').text)


def test_the_profile_sets_the_announcement_period_and_is_the_default():
    participant = _default_profile(_shipped_profiles(), 'participant')
    assert _duration_s(participant.find(
        f'{NS}rtps/{NS}builtin/{NS}discovery_config/{NS}leaseAnnouncement')) == 0.5
    # nothing else changed from Fast DDS's defaults
    assert [e.tag for e in participant.iter()][1:] == [
        f'{NS}{t}' for t in ('rtps', 'builtin', 'discovery_config', 'leaseAnnouncement', 'sec',
                             'nanosec')]


def test_the_profile_sets_the_writers_heartbeat_period_and_is_their_default():
    # a reliable reader that missed a sample gets it again at the writer's next heartbeat
    root = _shipped_profiles()
    writer = _default_profile(root, 'data_writer')
    assert _duration_s(writer.find(f'{NS}times/{NS}heartbeatPeriod')) == pytest.approx(0.1)
    assert [e.tag for e in writer.iter()][1:] == [
        f'{NS}{t}' for t in ('times', 'heartbeatPeriod', 'sec', 'nanosec')]
    assert {e.tag for e in root} == {f'{NS}participant', f'{NS}data_writer'}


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
    # one default per kind of entity (participant, data writer)
    assert Path(path).read_text().count('is_default_profile') == 2
