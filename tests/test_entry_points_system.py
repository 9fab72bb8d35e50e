"""Every node executable, stopped with Ctrl-C while it is still starting (importing numba,
MuJoCo, trimesh...): exit status 0 and no traceback (issue 13: clean exit on SIGINT always)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.system

EXECUTABLES = [('haptic_driver', 'driver_node'), ('haptic_control', 'control_node'),
               ('virtual_env', 'virtual_env_node'), ('haptic_frontend', 'frontend_bridge'),
               ('haptic_tools', 'recorder_node')]
# what a node writes if it gets that far goes to the test's folder, not the working directory
OUTPUTS = {'recorder_node': 'output', 'frontend_bridge': 'recording_dir'}


@pytest.mark.parametrize(('package', 'name'), EXECUTABLES)
def test_ctrl_c_during_start_up_is_a_clean_exit(package, name, tmp_path):
    from haptic_common.processes import ExecutableNotFoundError, NodeProcess, executable

    try:
        path = executable(package, name)
    except ExecutableNotFoundError as exc:
        pytest.skip(str(exc))
    command = [sys.executable, str(path)]
    if name in OUTPUTS:
        command += ['--ros-args', '-p', f'{OUTPUTS[name]}:={tmp_path / "out"}']
    proc = NodeProcess(command, domain_id=0, log_path=tmp_path / 'log')
    time.sleep(0.6)  # in the imports: each node needs seconds to get to main()
    assert proc.running(), proc.log
    proc.proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        code = proc.stop()
    assert code == 0, proc.log
    assert 'Traceback' not in proc.log and 'KeyboardInterrupt' not in proc.log, proc.log
