"""What a graph process leaves out of its start-up: BLAS threads, numba's BLAS probe and its
coverage hook (each checked in a fresh interpreter: they act on imports)."""

import json
import os
import subprocess
import sys

import pytest

from haptic_common.startup import BLAS_THREADS_VARIABLE, limit_blas_threads


def _fresh(code: str, **env: str) -> dict:
    environ = {k: v for k, v in os.environ.items() if k != BLAS_THREADS_VARIABLE}
    environ.update(env)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env=environ, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_one_blas_thread_unless_the_environment_says_otherwise(monkeypatch):
    monkeypatch.delenv(BLAS_THREADS_VARIABLE, raising=False)
    limit_blas_threads()
    assert os.environ[BLAS_THREADS_VARIABLE] == '1'
    monkeypatch.setenv(BLAS_THREADS_VARIABLE, '3')
    limit_blas_threads()
    assert os.environ[BLAS_THREADS_VARIABLE] == '3'


_THREADS = """
import json, os, sys
if sys.argv[-1] == 'limit':
    from haptic_common.startup import limit_blas_threads
    limit_blas_threads()
import numpy as np
np.ones((64, 64)) @ np.ones((64, 64))
print(json.dumps({'threads': len(os.listdir('/proc/self/task'))}))
"""


@pytest.mark.skipif(not os.path.isdir('/proc/self/task'), reason='needs /proc')
def test_numpy_starts_no_blas_worker_threads():
    limited = _fresh(_THREADS.replace("sys.argv[-1] == 'limit'", 'True'))
    assert limited['threads'] == 1
    if (os.cpu_count() or 1) > 1:  # the default: one thread per core (what is left out)
        assert _fresh(_THREADS.replace("sys.argv[-1] == 'limit'", 'False'))['threads'] > 1


_LEAN = """
import json, sys
from haptic_common.startup import lean_numba_import
with lean_numba_import():
    import numba
    import numpy as np

    @numba.njit
    def axpy(a, x, y):
        return a * x + y

    value = axpy(2.0, np.ones(3), np.ones(3)).sum()
seen = {'value': float(value), 'scipy_linalg': 'scipy.linalg' in sys.modules,
        'coverage_in_numba': numba.misc.coverage_support.coverage_available}
try:
    import coverage  # noqa: F401
    seen['coverage_importable_after'] = True
except ImportError:
    seen['coverage_importable_after'] = False

@numba.njit
def matmul(a, b):
    return np.dot(a, b)

seen['dot'] = float(matmul(np.eye(2), np.full((2, 2), 3.0)).sum())
seen['scipy_linalg_after_dot'] = 'scipy.linalg' in sys.modules
print(json.dumps(seen))
"""


def test_a_kernel_loads_without_scipy_or_coverage_and_blas_still_works_when_used():
    seen = _fresh(_LEAN)
    assert seen['value'] == 9.0
    assert seen['scipy_linalg'] is False          # the probe did not import scipy.linalg
    assert seen['coverage_in_numba'] is False     # numba did not import coverage
    try:
        import coverage  # noqa: F401
    except ImportError:
        pass
    else:  # hidden only from numba's import: afterwards it imports as usual
        assert seen['coverage_importable_after'] is True
    # a kernel that does use BLAS gets it, with scipy imported by numba as it types it
    assert seen['dot'] == 12.0
    assert seen['scipy_linalg_after_dot'] is True


def test_a_running_coverage_measurement_keeps_numbas_hook():
    pytest.importorskip('coverage')
    seen = _fresh('import coverage\n' + _LEAN)
    assert seen['coverage_in_numba'] is True


def test_nothing_is_deferred_once_numba_has_probed():
    # a process whose numba already probed keeps numba's own check for its BLAS users
    seen = _fresh('import json\nimport numba.np.arraymath\nfrom numba.np import linalg\n'
                  'own = linalg.ensure_blas\n'
                  'from haptic_common.startup import lean_numba_import\n'
                  'with lean_numba_import():\n    pass\n'
                  "print(json.dumps({'own': linalg.ensure_blas is own}))")
    assert seen['own'] is True
