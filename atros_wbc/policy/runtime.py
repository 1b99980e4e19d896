"""Policy runtime: runs an exported PRPN policy from ``policy.onnx`` + ``policy.json`` alone.

It keeps the observation history, builds the observation from a raw :class:`RobotState` and a
velocity command exactly as described by the metadata, runs the network with onnxruntime and
maps the action to motor-law targets. It implements the :class:`~atros_wbc.control.Controller`
protocol (``act``) and the action-policy protocol of the safety filter (``compute_action``).
Nothing here reads the training code or the robot constants: the metadata is the contract.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import onnxruntime as ort

from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.policy.metadata import PolicyLoadError, read_metadata


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_onnx_digest(onnx_path: Path, metadata: dict) -> None:
    """Raise :class:`PolicyLoadError` if ``policy.onnx`` is not the network ``policy.json`` was
    exported with (its ``onnx_sha256``)."""
    if file_digest(onnx_path) != metadata["onnx_sha256"]:
        raise PolicyLoadError(
            f"{onnx_path} is not the network {onnx_path.with_name('policy.json')} describes "
            "(SHA-256 differs): an export was interrupted or mixed; export again"
        )


def open_session(onnx_path: Path) -> ort.InferenceSession:
    """An onnxruntime session of ``onnx_path`` (CPU), or :class:`PolicyLoadError` for a file
    that is no ONNX network (empty, truncated)."""
    try:
        return ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise PolicyLoadError(f"{onnx_path} is not a readable ONNX network: {exc}") from None


class PolicyRuntime:
    """An exported policy as a controller. ``policy_dir`` holds policy.onnx and policy.json."""

    def __init__(self, policy_dir: str | Path) -> None:
        policy_dir = Path(policy_dir)
        onnx_path, meta_path = policy_dir / "policy.onnx", policy_dir / "policy.json"
        if not onnx_path.is_file():
            raise PolicyLoadError(f"policy file not found: {onnx_path}")
        self.metadata = meta = read_metadata(meta_path)
        check_onnx_digest(onnx_path, meta)
        obs, act, motor = meta["observation"], meta["action"], meta["motor"]
        self.control_dt = float(meta["control_dt"])
        self.history_length = int(obs["history_length"])
        self.command_ranges = np.asarray(meta["command"]["ranges"], dtype=float)
        """``(3, 2)`` the commands the policy was trained on: (vx [m/s], vy [m/s], yaw rate
        [rad/s]) x (low, high)."""
        self._terms = [(t["name"], int(t["dim"])) for t in obs["terms"]]
        self.frame_dim = int(obs["dim"])
        self._scales = obs["scales"]
        self._zeroed = np.asarray(obs["joint_pos_zeroed"], dtype=bool)
        self._offset = np.asarray(obs["joint_pos_offset"], dtype=float)
        self.action_scale = np.asarray(act["scale"], dtype=float)
        self.default_pos = np.asarray(act["default_joint_pos"], dtype=float)
        self.velocity_joint = np.asarray(act["velocity_target"], dtype=bool)
        self.ignored = np.asarray(act["ignored"], dtype=bool)
        self.action_clip = float(act["clip"])
        self.kp = np.asarray(motor["kp"], dtype=float)
        self.kd = np.asarray(motor["kd"], dtype=float)
        self.torque_limit = np.asarray(motor["torque_limit"], dtype=float)
        self.session = open_session(onnx_path)
        inputs = [i.name for i in self.session.get_inputs()]
        if inputs != meta["onnx"]["inputs"]:
            raise PolicyLoadError(
                f"{onnx_path} inputs {inputs} != metadata {meta['onnx']['inputs']}"
            )
        shape = self.session.get_inputs()[0].shape[-1]
        if shape != self.frame_dim:
            raise PolicyLoadError(
                f"{onnx_path} takes {shape} observation columns, metadata says {self.frame_dim}"
            )
        self.reset()

    def reset(self, state: RobotState | None = None) -> None:
        self.last_action = np.zeros(len(self.action_scale))
        self.history: np.ndarray | None = None
        self.velocity_estimate = np.zeros(3)

    def observation(self, state: RobotState, command: np.ndarray) -> np.ndarray:
        """The policy frame ``(F,)`` for ``state`` and ``command``, per the metadata."""
        w, x, y, z = state.quat
        # gravity direction (0, 0, -1) rotated into the body frame: -R^T e_z
        gravity = -np.array([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])
        joint_pos = (np.asarray(state.q) - self._offset) * self._scales["joint_pos"]
        joint_pos[self._zeroed] = 0.0
        values = {
            "command": np.asarray(command, dtype=float) * np.asarray(self._scales["command"]),
            "base_ang_vel": np.asarray(state.gyro) * self._scales["base_ang_vel"],
            "projected_gravity": gravity * self._scales["projected_gravity"],
            "joint_pos": joint_pos,
            "joint_vel": np.asarray(state.dq) * self._scales["joint_vel"],
            "last_action": self.last_action * self._scales["last_action"],
        }
        return np.concatenate([values[name] for name, _ in self._terms])

    def compute_action(self, state: RobotState, command: np.ndarray) -> np.ndarray:
        """Advance the history with the current frame and return the policy action ``(16,)``."""
        frame = self.observation(state, command).astype(np.float32)
        if self.history is None:
            self.history = np.tile(frame, (self.history_length, 1))
        else:
            self.history = np.roll(self.history, -1, axis=0)
            self.history[-1] = frame
        actions, velocity, _ = self.session.run(
            None, {"obs": frame[None], "history": self.history.reshape(1, -1)}
        )
        action = np.clip(actions[0].astype(float), -self.action_clip, self.action_clip)
        action[self.ignored] = 0.0
        self.velocity_estimate = velocity[0].astype(float)
        self.last_action = action
        return action

    def motor_command(self, action: np.ndarray) -> MotorCommand:
        """Motor-law inputs for ``action`` ``(16,)``: leg position targets [rad], wheel velocity
        targets [rad/s]. The ignored joints (metadata ``action.ignored``: the legged policy's
        braked wheels) get action 0 whatever ``action`` holds there, so that a filter or any
        other step between :meth:`compute_action` and here cannot release a brake."""
        action = np.where(self.ignored, 0.0, np.asarray(action, dtype=float))
        scaled = self.action_scale * action
        q = np.where(self.velocity_joint, 0.0, self.default_pos + scaled)
        dq = np.where(self.velocity_joint, scaled, 0.0)
        return MotorCommand(q=q, dq=dq, kp=self.kp.copy(), kd=self.kd.copy(), tau=np.zeros_like(q))

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        return self.motor_command(self.compute_action(state, command))
