"""Export a trained PRPN actor: ONNX + TorchScript + ``policy.json`` metadata.

The metadata is enough for an independent program to run the policy without this package:
observation layout (names, dims, order, scales, history length and order), action mapping
(scales, default pose, which joints take velocity targets), motor-law gains, control and
physics rates, joint order (model and hardware), and the ONNX input/output names.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import mujoco
import torch

from atros_wbc.policy.metadata import FORMAT_VERSION, validate_metadata
from atros_wbc.policy.prpn import PRPNActor
from atros_wbc.policy.runtime import file_digest
from atros_wbc.robot.constants import (
    ACTION_SCALE,
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NQ,
    FLOATING_BASE_NV,
    HARDWARE_MOTOR_NAMES,
    JOINT_NAMES,
    MODEL_FROM_HARDWARE,
    POLICY_KP,
    TORQUE_LIMIT,
    WHEEL_IDS,
    WHEEL_MASK,
)
from atros_wbc.robot.model import load_mujoco_model
from atros_wbc.sim.config import EnvConfig
from atros_wbc.sim.env import ACTION_CLIP
from atros_wbc.sim.observations import POLICY_TERMS
from atros_wbc.sim.scenarios import HEADING_GAIN
from atros_wbc.sim.terrain_types import GRASS_GROUND, HARD_GROUND


def policy_metadata(env_cfg: EnvConfig, variant: str, extra: dict | None = None) -> dict:
    """The ``policy.json`` content (format :data:`~atros_wbc.policy.metadata.FORMAT_VERSION`,
    ``policy.schema.json``) for a policy trained with ``env_cfg``, ``onnx_sha256`` aside."""
    obs = env_cfg.observations
    kd = env_cfg.motor_kd
    commands = env_cfg.commands
    rand = env_cfg.randomization
    delay = [rand.delay_steps[0] * env_cfg.physics_dt, rand.delay_steps[1] * env_cfg.physics_dt]
    model = load_mujoco_model()
    wheel_dof = model.jnt_dofadr[
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, JOINT_NAMES[WHEEL_IDS[0]])
    ]
    profiles = {"grass": GRASS_GROUND, "other terrain types": HARD_GROUND}
    return {
        "format_version": FORMAT_VERSION,
        "variant": variant,
        "joint_names": list(JOINT_NAMES),
        "hardware_motor_names": list(HARDWARE_MOTOR_NAMES),
        "model_from_hardware": MODEL_FROM_HARDWARE.tolist(),
        "mjcf": {
            "qpos_start": FLOATING_BASE_NQ,
            "qvel_start": FLOATING_BASE_NV,
            "joint_order": (
                "joint_names is the MJCF's joint order after the free joint: joint k is "
                "qpos[7 + k], qvel[6 + k], actuator k; model_from_hardware[i] is the model "
                "index of SDK2 motor slot i"
            ),
        },
        "observation": {
            "terms": [{"name": n, "dim": d} for n, d in POLICY_TERMS],
            "dim": sum(d for _, d in POLICY_TERMS),
            "scales": {
                "command": list(obs.command_scale),
                "base_ang_vel": obs.ang_vel_scale,
                "projected_gravity": 1.0,
                "joint_pos": obs.joint_pos_scale,
                "joint_vel": obs.joint_vel_scale,
                "last_action": 1.0,
            },
            "joint_pos_zeroed": [bool(w) for w in WHEEL_MASK],
            "joint_pos_offset": DEFAULT_JOINT_POS.tolist(),
            "history_length": obs.history_length,
            "history_order": "oldest_first",
            "history_includes_current": True,
            "history_reset": "first_frame",
            "last_action": "clipped",
            "base_ang_vel_source": (
                "training: the free joint's angular velocity, base frame (an ideal gyro "
                "aligned with the trunk); robot: the IMU gyroscope"
            ),
            "normalization": "in_graph",
            "frames": {
                "command": "body frame (vx m/s, vy m/s, yaw rate rad/s)",
                "base_ang_vel": "body frame rad/s",
                "projected_gravity": "unit gravity direction in the body frame",
                "joint_pos": "q - joint_pos_offset, rad, joint_names order",
                "joint_vel": "dq, rad/s, joint_names order",
            },
            "training_noise": (
                {
                    "base_ang_vel_radps": obs.ang_vel_noise,
                    "projected_gravity": obs.gravity_noise,
                    "joint_pos_rad": obs.joint_pos_noise,
                    "joint_vel_radps": obs.joint_vel_noise,
                }
                if obs.noise
                else {}
            ),
        },
        "action": {
            "dim": len(JOINT_NAMES),
            "scale": ACTION_SCALE.tolist(),
            "default_joint_pos": DEFAULT_JOINT_POS.tolist(),
            "velocity_target": [bool(w) for w in WHEEL_MASK],
            "ignored": [bool(w and env_cfg.wheels_braked) for w in WHEEL_MASK],
            "clip": ACTION_CLIP,
            "law": (
                "a = clip(network output, +-clip), ignored joints 0; legs: q* = default + "
                "scale * a, dq* = 0; wheels: dq* = scale * a (q* unused)"
            ),
        },
        "motor": {
            "kp": POLICY_KP.tolist(),
            "kd": kd.tolist(),
            "torque_limit": TORQUE_LIMIT.tolist(),
            "law": (
                "tau = clip(kp (q* - q) + kd (dq* - dq), tau_lo(dq), tau_hi(dq)): the motors' "
                "torque-speed envelope, current-limited at torque_limit, no motoring torque left "
                "at the velocity limit (atros_wbc.robot.actuation.torque_limits)"
            ),
            "rate_hz": 1.0 / env_cfg.physics_dt,
            "implementation": (
                f"MuJoCo {mujoco.__version__} general actuators (legs: gain kp, bias -kp q - kd "
                "dq; wheels: gain kd, bias -kd dq; forcerange = the envelope at each policy "
                "step's joint speeds), evaluated every physics step, implicitfast integrator; "
                "targets held for control_dt"
            ),
            "delay_s": delay,
        },
        "control_dt": env_cfg.control_dt,
        "physics_dt": env_cfg.physics_dt,
        "command": {
            "ranges": [list(r) for r in commands.final_ranges],
            "resample_interval_s": commands.resample_interval_s,
            "standing_fraction": commands.standing_fraction,
            "heading_gain": HEADING_GAIN,
            "heading": (
                "heading commands: yaw rate = clip(heading_gain * wrap(target yaw - yaw), "
                "+-ranges[2]) in training; a deployment sends the yaw rate directly"
            ),
        },
        "initial_state": {
            "joint_pos": DEFAULT_JOINT_POS.tolist(),
            "last_action": "zeros",
            "training_reset": {
                "joint_offset_rad": rand.init_joint_offset,
                "base_velocity_mps": rand.init_base_velocity,
                "roll_pitch_rad": rand.init_roll_pitch,
            },
            "deployment": (
                "stand up to joint_pos with a PD ramp, wheels still; the first policy frame "
                "fills the whole history"
            ),
        },
        "world": {
            "simulator": f"MuJoCo {mujoco.__version__}, physics_dt, elliptic cones, impratio 10",
            "terrain": env_cfg.terrain,
            "friction": {k: list(rand.friction or p.friction) for k, p in profiles.items()},
            "rolling_resistance": {k: p.rolling_resistance for k, p in profiles.items()},
            "wheel_frictionloss_Nm": float(model.dof_frictionloss[wheel_dof]),
        },
        "onnx": {"inputs": ["obs", "history"], "outputs": ["actions", "velocity", "latent"]},
        **(extra or {}),
    }


def export_policy(actor: PRPNActor, metadata: dict, out_dir: str | Path) -> dict[str, Path]:
    """Write ``policy.onnx``, ``policy.pt`` (TorchScript) and ``policy.json`` into ``out_dir``.

    Each file is written under a temporary name and renamed into place, ``policy.json`` last;
    it records the SHA-256 of ``policy.onnx`` (``onnx_sha256``), so an export interrupted
    between two renames leaves a pair that every loader refuses instead of a silent mismatch."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    module = actor.as_onnx().to("cpu").eval()
    inputs = module.get_dummy_inputs()
    paths = {
        "onnx": out / "policy.onnx",
        "torchscript": out / "policy.pt",
        "metadata": out / "policy.json",
    }
    tmp = {kind: path.with_name(f".{path.name}.tmp") for kind, path in paths.items()}
    torch.onnx.export(
        module,
        inputs,
        str(tmp["onnx"]),
        input_names=list(module.input_names),
        output_names=list(module.output_names),
        dynamic_axes={"obs": {0: "batch"}, "history": {0: "batch"}},
        opset_version=18,
        dynamo=False,
    )
    torch.jit.trace(module, inputs).save(str(tmp["torchscript"]))
    metadata = {**metadata, "onnx_sha256": file_digest(tmp["onnx"])}
    validate_metadata(metadata, "the exported policy.json")
    tmp["metadata"].write_text(json.dumps(metadata, indent=2))
    for kind in ("onnx", "torchscript", "metadata"):
        os.replace(tmp[kind], paths[kind])
    return paths


def export_checkpoint(
    run_dir: str | Path, out_dir: str | Path, checkpoint: str | Path | None = None
) -> dict[str, Path]:
    """Export checkpoint ``checkpoint`` (a file name inside ``run_dir``; its latest if None) of
    the training run in ``run_dir`` (its ``run.json`` rebuilds the policy) into ``out_dir``."""
    import contextlib
    import io

    from atros_wbc.policy.runner import latest_checkpoint
    from atros_wbc.policy.train import build_runner, native_settings

    run_dir = Path(run_dir)
    record = json.loads((run_dir / "run.json").read_text())
    settings = native_settings(record["settings"], num_envs=1, num_threads=1)
    path = run_dir / checkpoint if checkpoint else latest_checkpoint(run_dir)
    with contextlib.redirect_stdout(io.StringIO()):
        runner = build_runner(settings, None)
        runner.load(str(path), restore_env=False)
    extra = {
        "training": {
            "run": run_dir.name,
            "checkpoint": path.name,
            "iterations": runner.current_learning_iteration,
            "terrain": settings.terrain,
        }
    }
    meta = policy_metadata(runner.env.cfg, settings.variant, extra)
    return export_policy(runner.alg.get_policy(), meta, out_dir)
