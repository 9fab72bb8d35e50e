from glob import glob

from setuptools import find_packages, setup

package_name = 'haptic_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description='Launch file and experiment session of the haptic graph.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'session = haptic_bringup.session:main',
            'robustness = haptic_bringup.robustness:main',
        ],
    },
)
