"""Both install routes: the pip-installed `rv12l` and the colcon-built lib/rv12l_dynamics/rv12l."""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np

from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.robot.model import RobotModel

REPO = Path(__file__).resolve().parent.parent
POINT_ARGS = ['point', '--q', '10', '20', '30', '40', '50', '60', '--qd', '5', '-5', '5', '-5', '5', '-5',
              '--wrench', '10', '0', '-50', '0', '2', '0', '--json']


def expected_tau() -> np.ndarray:
    robot = RobotModel.default()
    q = np.radians([10, 20, 30, 40, 50, 60])
    qd = np.radians([5, -5, 5, -5, 5, -5])
    return InverseDynamics(robot).torque(q, qd, np.zeros(6), [10, 0, -50, 0, 2, 0], 'base')


def test_pip_installed_rv12l_runs():
    exe = Path(sys.prefix) / 'bin' / 'rv12l'
    assert exe.is_file(), 'pip install -e . must put rv12l into the environment bin/'
    out = subprocess.run([str(exe), *POINT_ARGS], capture_output=True, text=True, check=True)
    np.testing.assert_allclose(json.loads(out.stdout)['tau'], expected_tau(), rtol=1e-12)


def test_colcon_layout(colcon_install):
    share = colcon_install / 'rv12l_dynamics' / 'share'
    assert (share / 'rv12l_dynamics' / 'package.xml').is_file()
    assert (share / 'rv12l_dynamics' / 'config' / 'rv12l.urdf').is_file()
    assert (share / 'rv12l_dynamics' / 'config' / 'rv12l.yaml').is_file()
    for bag in ('paper_seam_jump', 'paper_seam_smooth', 'seam_with_wrench', 'gravity_only'):
        assert (share / 'rv12l_dynamics' / 'bags' / bag / 'metadata.yaml').is_file(), bag
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'rv12l_dynamics').is_file()
    assert (colcon_install / 'rv12l_dynamics' / 'lib' / 'rv12l_dynamics' / 'rv12l').is_file()


def test_colcon_built_rv12l_runs(colcon_install):
    exe = colcon_install / 'rv12l_dynamics' / 'lib' / 'rv12l_dynamics' / 'rv12l'
    # What `ros2 run rv12l_dynamics rv12l` does after `source install/setup.bash`.
    script = (f'source {colcon_install}/setup.bash && '
              f'python -c "import rv12l_dynamics.robot.model as m; print(m.__file__); print(m.default_urdf_path())" && '
              f'{exe} ' + ' '.join(POINT_ARGS))
    env = dict(os.environ, PATH=f'{sys.prefix}/bin:{os.environ["PATH"]}')
    out = subprocess.run(['bash', '-c', script], capture_output=True, text=True, check=True, env=env,
                         cwd=colcon_install)
    module_file, urdf, payload = out.stdout.splitlines()[:3]
    assert str(colcon_install) in module_file, 'the colcon-installed package must be the one imported'
    assert str(colcon_install) in urdf, 'the URDF must come from the installed share/ directory'
    np.testing.assert_allclose(json.loads(payload)['tau'], expected_tau(), rtol=1e-12)
