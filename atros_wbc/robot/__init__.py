"""The Go2W robot: constants, the motor law and action mapping, model loaders, state conversion."""

from atros_wbc.robot.actuation import (
    action_to_ctrl,
    action_to_targets,
    configure_actuators,
    motor_law,
    motor_torque,
)
from atros_wbc.robot.model import (
    ModelError,
    check_mujoco_model,
    compile_model,
    load_mujoco_model,
    load_pinocchio_model,
    load_robot_spec,
    standing_qpos,
)
from atros_wbc.robot.state import (
    mujoco_to_pinocchio,
    pinocchio_to_mujoco,
    quat_rotate,
    quat_rotate_inverse,
)

__all__ = [
    "ModelError",
    "action_to_ctrl",
    "action_to_targets",
    "check_mujoco_model",
    "compile_model",
    "configure_actuators",
    "load_mujoco_model",
    "load_pinocchio_model",
    "load_robot_spec",
    "motor_law",
    "motor_torque",
    "mujoco_to_pinocchio",
    "pinocchio_to_mujoco",
    "quat_rotate",
    "quat_rotate_inverse",
    "standing_qpos",
]
