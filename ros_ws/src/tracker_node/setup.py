from setuptools import find_packages, setup

package_name = 'tracker_node'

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
    description="Per-robot distributed GM-PHD tracker: filter, T-GC selection, GMF/AMF fusion, cardinality consensus, and its node.",
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'tracker = tracker_node.tracker_ros:main',
        ],
    },
)
