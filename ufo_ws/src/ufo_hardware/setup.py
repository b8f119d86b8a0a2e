from glob import glob

from setuptools import find_packages, setup

package_name = 'ufo_hardware'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ufo maintainers',
    maintainer_email='maintainers@ufo-flight.org',
    description='Hardware of a ufo platform: the PX4 flight controller over MAVLink and the '
                'MPU-9250 module IMUs.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mavlink_bridge = ufo_hardware.mavlink_bridge_node:main',
            'px4_check = ufo_hardware.px4_check_node:main',
            'imu_driver = ufo_hardware.imu_driver_node:main',
        ],
    },
)
