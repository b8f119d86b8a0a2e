from setuptools import find_packages, setup

package_name = 'ufo_common'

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
    description='What every ufo package shares: arrays and shape checks, YAML, rotations, time '
                'stamps, gravity, the module hardware schema and the topic contract.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'play = ufo_common.bag_player:main',
        ],
    },
)
