"""The topic contract: names of docs/interfaces.md, importable without ROS."""

import subprocess
import sys

from haptic_common import contract


def test_legs_and_frame():
    assert contract.LEG_NAMES == ('leg_1', 'leg_2', 'leg_3', 'leg_4', 'leg_5', 'leg_6')
    assert contract.BASE_FRAME == 'base'


def test_topics_are_relative_but_clock_and_diagnostics():
    absolute = {name for name in contract.RECORDED_TOPICS if name.startswith('/')}
    assert absolute == {contract.DIAGNOSTICS}
    assert contract.CLOCK == '/clock'


def test_ros_free_modules_import_no_rclpy():
    code = ('import sys; import haptic_common.contract, haptic_common.rotations, '
            'haptic_common.jit, haptic_common.realtime; print("rclpy" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == 'False'
