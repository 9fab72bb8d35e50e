"""Console scripts of haptic_control (setup.py): the node's module is imported inside
:func:`haptic_common.entry.run`, so Ctrl-C while it is still importing ends quietly."""

from haptic_common.entry import run


def control_node() -> int:
    return run('haptic_control.control_node:main')
