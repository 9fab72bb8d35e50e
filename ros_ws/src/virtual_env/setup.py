from glob import glob

from setuptools import find_packages, setup

package_name = 'virtual_env'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['*_parameters.yaml']},  # the nodes' parameter specs
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/scenes', glob('scenes/*.yaml')),
        ('share/' + package_name + '/meshes', glob('meshes/*.stl')),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description=(
        'Virtual environment node: FCL collision of a dental drill with meshes, publishes '
        'the reference wrench.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'virtual_env_node = virtual_env.entry_points:virtual_env_node',
        ],
    },
)
