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


def test_ctrl_c_turned_into_an_unchained_error_is_a_quiet_exit(fake_module, capsys):
    # what numba's _dispatcher does: it prints the KeyboardInterrupt of its import and raises
    # a bare ImportError "numba._devicearray failed to import" (no cause, no context)
    name = fake_module('entry_probe_bare', 'import os, signal\ntry:\n'
                       '    os.kill(os.getpid(), signal.SIGINT)\n'
                       '    import time\n    time.sleep(5)\n'
                       'except KeyboardInterrupt:\n    pass\n'
                       'raise ImportError("numba._devicearray failed to import")\n')
    previous = signal.getsignal(signal.SIGINT)
    assert run(f'{name}:main') == 0
    assert 'stopped while starting' in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is previous
    # the next run starts afresh: an error without a signal is raised
    bad = fake_module('entry_probe_bare_after', 'raise ImportError("a real one")\n')
    with pytest.raises(ImportError, match='a real one'):
        run(f'{bad}:main')


def test_ctrl_c_swallowed_by_a_c_callback_is_a_quiet_exit(fake_module, capsys):
    # what llvmlite's object-cache callback does while numba compiles during an import: the
    # KeyboardInterrupt raised inside a ctypes callback cannot leave it; Python prints it as
    # "Exception ignored on calling ctypes callback function" with a traceback, and the
    # import goes on to the end (seen once in a CI run of frontend_bridge)
    name = fake_module('entry_probe_callback', 'import ctypes, os, signal\n'
                       'def notify():\n'
                       '    os.kill(os.getpid(), signal.SIGINT)\n'
                       '    sum(range(10))\n'
                       'ctypes.CFUNCTYPE(None)(notify)()\n'
                       'def main():\n'
                       '    raise AssertionError("main ran after the Ctrl-C")\n')
    previous = sys.unraisablehook
    assert run(f'{name}:main') == 0
    err = capsys.readouterr().err
    assert 'stopped while starting' in err
    assert 'Traceback' not in err and 'Exception ignored' not in err, err
    assert sys.unraisablehook is previous  # restored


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


def test_the_node_module_is_imported_with_one_blas_thread(fake_module, monkeypatch):
    # haptic_common.startup: set before the node's module (and numpy) is imported
    monkeypatch.delenv('OPENBLAS_NUM_THREADS', raising=False)
    name = fake_module('entry_probe_blas', 'import os\n'
                       "THREADS = os.environ.get('OPENBLAS_NUM_THREADS')\n"
                       'def main():\n    return int(THREADS)\n')
    assert run(f'{name}:main') == 1
