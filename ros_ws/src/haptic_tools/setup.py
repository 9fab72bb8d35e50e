from setuptools import find_packages, setup

package_name = 'haptic_tools'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['*_parameters.yaml']},  # the nodes' parameter specs
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description=(
        'Recording and offline tools of the haptic graph: recorder node (rosbag2 MCAP), '
        'bag I/O, the experiment report.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = haptic_tools.entry_points:recorder_node',
        ],
    },
)
