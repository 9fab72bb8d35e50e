"""Fixtures of every test layer (package tests under ros_ws/src/*/test, tests/, benchmarks/).

* ``device``: the shipped device model (haptic_model's config/device.yaml), loaded once;
* ``ros_domain_id``: a ROS domain id reserved for this test alone, also against concurrent
  test runs on the same machine (``haptic_common.domain``: a lock file under /tmp);
* ``ros_context``: an initialised rclpy Context on that domain, shut down afterwards.

Process start/stop for the system tests is in tests/conftest.py.

The test process's own participants (watchers, in-process nodes) use the graph's Fast DDS
profile, as the nodes do (``haptic_common.dds_profile``; set before any participant exists):
a watcher on Fast DDS's defaults announces itself every 3 s, and a node (re)started into the
graph sometimes heard of it only then (README, issue 13: restart time).
"""

import pytest

try:
    from haptic_common.dds_profile import use_shipped_profile
except ImportError:  # the workspace is not built: the tests that need it skip
    pass
else:
    use_shipped_profile()


@pytest.fixture(scope='session')
def device():
    from haptic_model import DeviceModel, default_config_path

    return DeviceModel.from_yaml(default_config_path('device.yaml'))


@pytest.fixture
def ros_domain_id():
    from haptic_common.domain import reserve_domain_id

    with reserve_domain_id() as reservation:
        yield reservation.domain_id


@pytest.fixture
def ros_context(ros_domain_id):
    import rclpy

    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    yield context
    rclpy.try_shutdown(context=context)
