"""The robot in a physics engine (MuJoCo): a plant that steps itself.

See ``docs/physics.md``. Needs the ``physics`` extra
(``pip install "wmr-control[physics]"``).
"""

from wmr_control.physics.mjcf import Contact, robot_mjcf
from wmr_control.physics.mujoco_plant import OUTPUTS, MujocoPlant, mujoco_plant

__all__ = ["Contact", "MujocoPlant", "OUTPUTS", "mujoco_plant", "robot_mjcf"]
