"""The one set of numba options of every kernel module of the workspace (``_*kernels.py``).

``cache``: compiled once (``make setup`` runs the warm-up) and loaded by every later process;
``nogil``: a device loop or executor thread keeps running while another thread computes;
``error_model='numpy'``: a division by zero gives inf/nan (checked by the callers) instead of
raising inside the 1 kHz path, and lets numba drop the zero checks; no ``fastmath``: results
must not depend on the compiler's reordering (lockstep runs are compared bit for bit).
"""

from __future__ import annotations

JIT_OPTIONS = {'cache': True, 'nogil': True, 'fastmath': False, 'error_model': 'numpy'}
