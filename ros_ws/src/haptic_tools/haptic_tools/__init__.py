"""Offline and recording tools of the haptic graph: the recorder node, bag I/O, the report.

Kept apart from the 1 kHz nodes so that the control and driver packages do not pull in
rosbags and matplotlib, and so that a machine that only records or reports needs neither
MuJoCo nor numba.
"""
