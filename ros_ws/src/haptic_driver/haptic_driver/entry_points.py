"""Console scripts of haptic_driver (setup.py): the node's module is imported inside
:func:`haptic_common.entry.run`, so Ctrl-C while it is still importing ends quietly."""

from haptic_common.entry import run


def driver_node() -> int:
    return run('haptic_driver.driver_node:main')
