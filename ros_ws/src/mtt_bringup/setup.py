from glob import glob

from setuptools import find_packages, setup

package_name = 'mtt_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_dir={'': '.'},  # editable installs: a .pth file naming this folder, setuptools' import finder warns
    package_data={'mtt_bringup': ['presets/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('mtt_bringup/presets/*.yaml') + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='MRMTT developers',
    maintainer_email='dev@example.com',
    description='Bringup of the multi-robot tracking team: scenario presets, headless engine, '
                'orchestration of the ROS nodes, the user commands and recording inspection.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'start_team = mtt_bringup.commands.start_team:main',
            'simulate = mtt_bringup.commands.simulate:main',
            'inspect_bag = mtt_bringup.commands.inspect_bag:main',
            'sweep = mtt_bringup.commands.sweep:main',
            'plot_sweep = mtt_bringup.commands.plot_sweep:main',
            'team_recorder = mtt_bringup.team_recorder_ros:main',
            'fuzzer = mtt_bringup.fuzzer_ros:main',
        ],
    },
)
