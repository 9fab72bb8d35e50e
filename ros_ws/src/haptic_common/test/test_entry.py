"""entry.run: the node's module imported inside it; Ctrl-C or SIGTERM during that import is a
quiet exit 0, and the function's status is the exit status otherwise."""

import signal
import sys

import pytest

from haptic_common.entry import run


@pytest.fixture
def fake_module(tmp_path, monkeypatch):
    def make(name: str, body: str) -> str:
        (tmp_path / f'{name}.py').write_text(body)
        monkeypatch.syspath_prepend(str(tmp_path))
        sys.modules.pop(name, None)
        return name
    return make


def test_the_function_status_is_returned(fake_module):
    name = fake_module('entry_probe_ok', 'def main():\n    return 7\n')
    assert run(f'{name}:main') == 7


def test_ctrl_c_while_importing_is_a_quiet_exit(fake_module, capsys):
    name = fake_module('entry_probe_int', 'raise KeyboardInterrupt\n')
    assert run(f'{name}:main') == 0
    assert 'stopped while starting' in capsys.readouterr().err


def test_ctrl_c_turned_into_an_import_error_is_a_quiet_exit(fake_module, capsys):
    # what rclpy's C extension does with a KeyboardInterrupt during its initialisation
    name = fake_module('entry_probe_ext', 'try:\n    raise KeyboardInterrupt\n'
                       'except KeyboardInterrupt as exc:\n'
                       '    raise ImportError("initialization failed") from exc\n')
    assert run(f'{name}:main') == 0
    assert 'stopped while starting' in capsys.readouterr().err


def test_sigterm_while_importing_is_a_quiet_exit(fake_module):
    name = fake_module('entry_probe_term',
                       'import os, signal\nos.kill(os.getpid(), signal.SIGTERM)\n'
                       'import time\ntime.sleep(5)\n')
    previous = signal.getsignal(signal.SIGTERM)
    assert run(f'{name}:main') == 0
    assert signal.getsignal(signal.SIGTERM) is previous  # restored for run_node


def test_an_import_error_is_not_swallowed(fake_module):
    name = fake_module('entry_probe_bad', 'import no_such_module_here\n')
    with pytest.raises(ModuleNotFoundError):
        run(f'{name}:main')


def test_ctrl_c_while_importing_after_an_early_participant_shuts_it_down(fake_module):
    import rclpy

    from haptic_common import node as node_module

    name = fake_module('entry_probe_early', 'import rclpy\nassert rclpy.ok()\n'
                       'raise KeyboardInterrupt\n')
    assert run(f'{name}:main', early_participant=True) == 0
    assert node_module._EARLY_NODE is None and not rclpy.ok()
