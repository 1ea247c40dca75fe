from setuptools import find_packages, setup

package_name = 'mtt_runtime'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_dir={'': '.'},  # editable installs: a .pth file naming this folder, setuptools' import finder warns
    package_data={'mtt_runtime': ['fastdds_localhost.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='MRMTT developers',
    maintainer_email='dev@example.com',
    description='What every team node shares: main(), spinning, the ready barrier, typed parameters, throttled logging, rejection counts, the robot-loss schedule, the packet-drop rule and the Fast DDS profiles.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
)
