"""Start a node's ``main`` from its console script, quietly when Ctrl-C comes during start-up.

A node's module imports numba, MuJoCo, trimesh or FCL: seconds before ``main`` runs (tens of
seconds on a loaded machine), during which Python's default SIGINT handler would end the
process with a KeyboardInterrupt traceback. The console scripts therefore point at a small
function of each package (``<package>/entry_points.py``) that imports the node's module here,
where Ctrl-C (or SIGTERM) during the import ends the process with status 0 and one line. Once
``main`` runs, :func:`haptic_common.node.run_node` handles the signals.
"""

from __future__ import annotations

import importlib
import signal
import sys
from typing import Any


def _on_sigterm(*_: Any) -> None:
    raise KeyboardInterrupt  # what SIGINT raises: one way out of the import for both


def _interrupted(exc: BaseException) -> bool:
    """Ctrl-C (or SIGTERM), also when an extension module's initialisation turned it into
    another error (rclpy's C extension raises ImportError "initialization failed" from the
    KeyboardInterrupt that came during its import)."""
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
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread
        previous = None
    started = False
    try:
        if early_participant:
            from .node import start_participant

            start_participant()
            started = True
        module = importlib.import_module(module_name)
    except BaseException as exc:  # noqa: B036 - Ctrl-C only, anything else is re-raised
        if not _interrupted(exc):
            raise
        if started:
            from .node import stop_participant

            stop_participant()
        print(f'{module_name}: stopped while starting', file=sys.stderr, flush=True)
        return 0
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return getattr(module, function)()
