from setuptools import find_packages, setup

package_name = 'haptic_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['*_parameters.yaml']},  # the nodes' parameter specs
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config/calibration.yaml: the device's identified actuator constants, the default of
        # control_node's calibration_file (python -m haptic_driver.identification writes it)
        ('share/' + package_name + '/config', ['config/calibration.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description=(
        '1 kHz control node of the 6-PSU haptic device: forward kinematics, '
        'computed-torque feed-forward, PI force loop.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'control_node = haptic_control.entry_points:control_node',
        ],
    },
)
