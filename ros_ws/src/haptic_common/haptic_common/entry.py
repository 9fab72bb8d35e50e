"""Start a node's ``main`` from its console script, quietly when Ctrl-C comes during start-up.

A node's module imports numba, MuJoCo, trimesh or FCL: seconds before ``main`` runs (tens of
seconds on a loaded machine), during which Python's default SIGINT handler would end the
process with a KeyboardInterrupt traceback. The console scripts therefore point at a small
function of each package (``<package>/entry_points.py``) that imports the node's module here,
where Ctrl-C (or SIGTERM) during the import ends the process with status 0 and one line, also
when the KeyboardInterrupt came inside a C callback that cannot pass it on. Once
``main`` runs, :func:`haptic_common.node.run_node` handles the signals. The import also leaves
out what :mod:`haptic_common.startup` lists (BLAS threads, numba's BLAS probe and coverage
hook: ~0.4 s of CPU of a restart).
"""

from __future__ import annotations

import importlib
import signal
import sys
from typing import Any

from .startup import lean_numba_import, limit_blas_threads

_SIGNALLED: list[int] = []
"""The SIGINT/SIGTERM that came during the import (see :func:`_on_signal`)."""


def _on_signal(signum: int, _frame: Any) -> None:
    # Raise what SIGINT raises by default (one way out of the import for both signals), and
    # remember it: an extension module's initialisation may turn the KeyboardInterrupt into
    # another error without chaining it (numba's _dispatcher printed the KeyboardInterrupt
    # and raised a bare ImportError "numba._devicearray failed to import").
    _SIGNALLED.append(signum)
    raise KeyboardInterrupt


def _quiet_unraisable(previous: Any) -> Any:
    """An ``sys.unraisablehook`` that drops the KeyboardInterrupt :func:`_on_signal` raised
    where it could not propagate (a ctypes callback: llvmlite's object cache while numba
    compiles) -- :func:`run` stops for it all the same -- and passes anything else on."""
    def hook(unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and _SIGNALLED:
            return
        previous(unraisable)
    return hook


def _interrupted(exc: BaseException) -> bool:
    """Ctrl-C (or SIGTERM), also when an extension module's initialisation turned it into
    another error: chained (rclpy's C extension raises ImportError "initialization failed"
    from the KeyboardInterrupt that came during its import) or not (numba; the signal was
    seen by :func:`_on_signal`)."""
    if _SIGNALLED:
        return True
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def run(target: str, *, early_participant: bool = False) -> int:
    """Import ``'package.module:function'`` and return what the function returns.

    ``early_participant``: the function runs its node with :func:`haptic_common.node.run_node`
    (``args=None``), whose DDS participant is then created before the import
    (:func:`haptic_common.node.start_participant`), so that discovery overlaps it.
    """
    module_name, _, function = target.partition(':')
    limit_blas_threads()  # before numpy's import (haptic_common.startup)
    _SIGNALLED.clear()
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[signum] = signal.signal(signum, _on_signal)
        except ValueError:  # not the main thread
            break
    previous_unraisable = sys.unraisablehook
    sys.unraisablehook = _quiet_unraisable(previous_unraisable)
    started = False
    try:
        if early_participant:
            from .node import start_participant

            start_participant()
            started = True
        with lean_numba_import():
            module = importlib.import_module(module_name)
        if _SIGNALLED:  # the KeyboardInterrupt was swallowed on its way (a C callback)
            raise KeyboardInterrupt
    except BaseException as exc:  # noqa: B036 - Ctrl-C only, anything else is re-raised
        if not _interrupted(exc):
            raise
        if started:
            from .node import stop_participant

            stop_participant()
        print(f'{module_name}: stopped while starting', file=sys.stderr, flush=True)
        return 0
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        sys.unraisablehook = previous_unraisable
    return getattr(module, function)()
