from setuptools import find_packages, setup

package_name = 'haptic_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the nodes' Fast DDS participant profile (haptic_common.dds_profile)
        ('share/' + package_name + '/config', ['config/fastdds_profiles.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description=(
        'Shared pieces of the haptic graph: topic contract, QoS, raw CDR, rotations, '
        'real-time scheduling, node entry point.'
    ),
    license='Apache-2.0',
)
