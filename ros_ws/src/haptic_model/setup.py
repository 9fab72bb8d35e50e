from setuptools import find_packages, setup

package_name = 'haptic_model'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/device.yaml', 'config/hands.yaml',
                                               'config/user.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Haptic stack maintainers',
    maintainer_email='haptics@example.com',
    description=(
        'ROS-free math core of the 6-PSU haptic device: kinematics, Lagrangian dynamics, '
        'user model.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'haptic_dynamics_analysis = haptic_model.analysis:main',
            'identify_user = haptic_model.identify_user:main',
        ],
    },
)
