"""Installs rv12l_dynamics the ament_python way (colcon) and the pip way (.venv)."""

from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'rv12l_dynamics'


def tree(folder):
    """data_files entries installing `folder` (e.g. bags/, whose bags are folders) as it is."""
    entries = []
    for root, _dirs, files in os.walk(folder):
        if files:
            entries.append((f'share/{PACKAGE}/{root}', sorted(os.path.join(root, f) for f in files)))
    return sorted(entries)

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*'))),
        *tree('bags'),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='rv12l_dynamics maintainers',
    maintainer_email='rv12l-dynamics@example.com',
    description='Feedforward dynamics, seam planning and jump detection for 6-axis welding arms',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            f'rv12l = {PACKAGE}.entry_points:rv12l',
            f'torque_node = {PACKAGE}.entry_points:torque_node',
        ],
    },
)
