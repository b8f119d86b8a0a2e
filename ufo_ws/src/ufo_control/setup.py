from setuptools import find_packages, setup

package_name = 'ufo_control'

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
    description='Adaptive geometric flight controller of a ufo platform (paper Section V).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = ufo_control.controller_node:main',
        ],
    },
)
