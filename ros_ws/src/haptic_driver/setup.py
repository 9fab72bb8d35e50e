from setuptools import find_packages, setup

package_name = 'haptic_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['*_parameters.yaml']},  # the nodes' parameter specs
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config/driver.yaml: the simulated plant; config/robustness.yaml: ranges of random
        # plants (haptic_driver.plant)
        ('share/' + package_name + '/config', ['config/driver.yaml', 'config/robustness.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description=(
        'Driver node of the 6-PSU haptic device, with the simulated device as embedded '
        'default and a UDP backend for real hardware.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'driver_node = haptic_driver.entry_points:driver_node',
        ],
    },
)
