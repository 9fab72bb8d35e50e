# rosdep keys for the Python packages this workspace takes from PyPI (no Debian package in
# Ubuntu 24.04, or one too old). Add as a source before `rosdep install`:
#   echo "yaml file://$PWD/rosdep/haptic_stack.yaml" | \
#     sudo tee /etc/ros/rosdep/sources.list.d/50-haptic-stack.list && rosdep update
python3-mujoco:
  ubuntu:
    pip:
      packages: [mujoco]
  debian:
    pip:
      packages: [mujoco]
python3-fcl:
  ubuntu:
    pip:
      packages: [python-fcl]
  debian:
    pip:
      packages: [python-fcl]
python3-trimesh:
  ubuntu:
    pip:
      packages: [trimesh]
  debian:
    pip:
      packages: [trimesh]
python3-rosbags:
  ubuntu:
    pip:
      packages: [rosbags]
  debian:
    pip:
      packages: [rosbags]
python3-numba:
  ubuntu:
    pip:
      packages: [numba]
  debian:
    pip:
      packages: [numba]
python3-pynrrd:
  ubuntu:
    pip:
      packages: [pynrrd]
  debian:
    pip:
      packages: [pynrrd]
python3-foxglove-sdk:
  ubuntu:
    pip:
      packages: [foxglove-sdk]
  debian:
    pip:
      packages: [foxglove-sdk]
