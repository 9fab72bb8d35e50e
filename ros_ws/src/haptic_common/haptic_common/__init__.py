"""Shared pieces of the haptic graph's packages: the contract and the helpers every node uses.

No nodes and no MuJoCo here. The modules that need rclpy import it themselves, so the ROS-free
ones can be used by the ROS-free core (``haptic_model``) too.
"""
