from setuptools import find_packages, setup

package_name = 'ufo_estimation'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ufo maintainers',
    maintainer_email='maintainers@ufo-flight.org',
    description='IMU aggregation and IMU-based geometry calibration of a ufo platform '
                '(paper Section IV).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'imu_aggregator = ufo_estimation.imu_aggregator_node:main',
            'calibration = ufo_estimation.calibration_node:main',
            'calibrate_bag = ufo_estimation.calibrate_bag:main',
            'calibration_replay = ufo_estimation.calibration_replay:main',
        ],
    },
)
