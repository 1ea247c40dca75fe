from setuptools import find_packages, setup

package_name = 'mtt_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_dir={'': '.'},  # editable installs: a .pth file naming this folder, setuptools' import finder warns
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='MRMTT developers',
    maintainer_email='dev@example.com',
    description="The team's message codec: domain types and their validated conversion to and from common_interfaces messages, topic names, QoS profiles, markers.",
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
)
