"""Console scripts of haptic_tools (setup.py): the node's module is imported inside
:func:`haptic_common.entry.run`, so Ctrl-C while it is still importing ends quietly, and
the DDS participant is created first, so that discovery overlaps the import."""

from haptic_common.entry import run


def recorder_node() -> int:
    return run('haptic_tools.recorder_node:main', early_participant=True)
