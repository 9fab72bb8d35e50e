from glob import glob

from setuptools import find_packages, setup

package_name = 'haptic_frontend'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the page bundled by `npm run build` (make setup runs it before colcon)
        ('share/' + package_name + '/web', glob('web/dist/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description='Foxglove WebSocket bridge and browser view of the haptic dental simulator.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'frontend_bridge = haptic_frontend.entry_points:frontend_bridge',
        ],
    },
)
