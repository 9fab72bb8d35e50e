"""Console scripts of haptic_frontend (setup.py): the node's module is imported inside
:func:`haptic_common.entry.run`, so Ctrl-C while it is still importing ends quietly."""

from haptic_common.entry import run


def frontend_bridge() -> int:
    return run('haptic_frontend.bridge_node:main')
