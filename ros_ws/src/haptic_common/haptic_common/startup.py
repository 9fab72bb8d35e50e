"""What a graph process leaves out of its start-up (issue 13: output flows <= 2 s after a restart).

:func:`haptic_common.entry.run` applies these before it imports a node's module. Each is work
that the libraries do at import for features the graph's processes do not use, measured on a
restart of ``virtual_env_node`` (tooth scene; the README's restart-time figures):

* **BLAS threads.** numpy's OpenBLAS starts a worker thread per core at import, and they spin
  while they wait: 0.19 s of CPU during a node's start-up on this 2-core machine. The graph's
  matrices are 6 x 6 or smaller, where threads gain nothing, so ``OPENBLAS_NUM_THREADS`` is 1
  unless the environment sets it.
* **numba's BLAS probe.** The first kernel a process loads makes numba import
  ``numba.np.arraymath``, which imports ``scipy.linalg`` (0.16 s, 0.28 s of CPU) only to learn
  whether ``np.dot`` and ``np.linalg`` can be offered to kernels. The graph's kernels use
  neither (their 6 x 6 solves are written out, ``haptic_model._kernels``). The probe is
  answered "available" (scipy is a dependency); a kernel that does use BLAS still gets scipy,
  imported when numba types it, with numba's own checks.
* **numba's coverage hook.** ``import numba`` imports ``coverage`` (colcon-core's pytest-cov
  installs it) to report compiled lines to a running coverage measurement: 0.05 s. It is
  hidden from numba's import unless a measurement is running (``coverage`` already imported).
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import os
import sys

BLAS_THREADS_VARIABLE = 'OPENBLAS_NUM_THREADS'


def limit_blas_threads() -> None:
    """One BLAS thread, unless the environment asks for more. Before numpy is imported."""
    os.environ.setdefault(BLAS_THREADS_VARIABLE, '1')


def _defer_numba_blas_probe() -> None:
    if 'numba.np.arraymath' in sys.modules:  # probed already: nothing left to defer
        return
    from numba.np import linalg

    if getattr(linalg.ensure_blas, 'deferred_probe', False):
        return
    ensure_blas = linalg.ensure_blas

    def probe() -> None:
        # numba.np.arraymath binds this function at its import and calls it once, to decide
        # whether to offer BLAS; later users look ensure_blas up in numba.np.linalg again,
        # which is numba's own function from here on.
        linalg.ensure_blas = ensure_blas

    probe.deferred_probe = True  # type: ignore[attr-defined]
    linalg.ensure_blas = probe


@contextlib.contextmanager
def lean_numba_import() -> Iterator[None]:
    """Import numba (inside the block) without its coverage hook and its BLAS probe."""
    hide_coverage = 'coverage' not in sys.modules
    if hide_coverage:
        sys.modules['coverage'] = None  # type: ignore[assignment]  # import -> ImportError
    try:
        try:
            _defer_numba_blas_probe()
        except ImportError:  # no numba, or a numba without this module: nothing to skip
            pass
        yield
    finally:
        if hide_coverage and sys.modules.get('coverage', 0) is None:
            del sys.modules['coverage']  # a later ``import coverage`` works as usual
