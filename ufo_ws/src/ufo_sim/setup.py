from glob import glob

from setuptools import find_packages, setup

package_name = 'ufo_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config/sim_profiles', glob('config/sim_profiles/*.yaml')),
        ('share/' + package_name + '/platforms', glob('platforms/*.yaml')),
        ('share/' + package_name + '/paper', glob('paper/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ufo maintainers',
    maintainer_email='maintainers@ufo-flight.org',
    description='PyBullet simulation of ufo platforms and the sim-in-the-loop demo.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = ufo_sim.sim_node:main',
            'sim_graph = ufo_sim.graph:main',
            'demo = ufo_sim.demo:main',
            'recorder = ufo_sim.recorder_node:main',
            'random_platform = ufo_sim.random_platform:main',
            'experiments = ufo_sim.experiments:main',
            'fault_report = ufo_sim.fault_report:main',
        ],
    },
)
