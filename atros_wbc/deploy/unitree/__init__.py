"""The ``unitree`` backend: a Go2W (or the sim-to-sim bridge) over Unitree SDK2 DDS.

One module per concern; every name is importable from this package:

* :mod:`~atros_wbc.deploy.unitree.sdk`: the SDK, imported on first use;
* :mod:`~atros_wbc.deploy.unitree.channels`: topics, the one DDS participant per process,
  sample writers and readers, closing channels;
* :mod:`~atros_wbc.deploy.unitree.codec`: the messages as the SDK's IDL objects and the
  robot's CRC (the reference);
* :mod:`~atros_wbc.deploy.unitree.wire`: the same messages as bytes (the codec in use);
* :mod:`~atros_wbc.deploy.unitree.robot`: :class:`Go2WRobot`;
* :mod:`~atros_wbc.deploy.unitree.motion`: releasing the robot's motion service.

The robot's low-level interface is two DDS topics of ``unitree_go`` messages:

* ``rt/lowstate`` (:data:`LOWSTATE_TOPIC`), ``LowState_``, published by the robot at 500 Hz:
  IMU (quaternion w, x, y, z base to world, gyroscope [rad/s] and accelerometer [m/s^2] in the
  base frame, roll-pitch-yaw [rad]), per motor ``q`` [rad], ``dq`` [rad/s], ``tau_est`` [N m],
  a millisecond ``tick``, battery ``power_v`` [V] / ``power_a`` [A], and a CRC32.
* ``rt/lowcmd`` (:data:`LOWCMD_TOPIC`), ``LowCmd_``, written by the controller: per motor
  ``mode`` (0x01 = servo), ``q``, ``dq``, ``kp``, ``kd``, ``tau`` (the drivers apply
  ``tau + kp (q - q_meas) + kd (dq - dq_meas)``), a header and a CRC32 that the robot checks
  (it ignores a command whose CRC is wrong).

Both messages have 20 motor slots; slots 0..15 are the Go2W's motors in SDK2 order
(:data:`~atros_wbc.robot.constants.HARDWARE_MOTOR_NAMES`: FR, FL, RR, RL hip, thigh, calf,
then the four wheels), slots 16..19 are unused. Everything this package returns is in **model
joint order** and SI units; the reordering happens here and nowhere else. Floats travel as
float32.

Messages travel as their serialized bytes: :class:`LowStateEncoder` / :class:`LowCmdEncoder`
build them in a preallocated buffer and :func:`lowstate_from_wire` / :func:`lowcmd_from_wire`
check and decode them, over :class:`SampleWriter` / :class:`SampleReader` (keep-last 1). The
bytes are those of the SDK's IDL objects through cyclonedds-python's serializer, about 10x
cheaper to make and to read; :func:`encode_lowcmd`, :func:`decode_lowstate` and the other
functions on IDL objects are the reference the codec is tested against.

The SDK (``unitree-sdk2py`` and ``cyclonedds``, the ``hardware`` extra) is imported only when a
function needs it, so this package imports without it; :class:`HardwareUnavailable` says how to
install it. The SDK's DDS participant is one per process: :func:`initialize_channels` is the
guard that :class:`Go2WRobot` and :class:`~atros_wbc.deploy.bridge.SimDDSBridge` both go
through.
"""

from atros_wbc.deploy.unitree.channels import (
    LOWCMD_TOPIC,
    LOWSTATE_TOPIC,
    MAX_DOMAIN_ID,
    ChannelError,
    SampleReader,
    SampleWriter,
    channels_config,
    close_channel,
    initialize_channels,
    network_interfaces,
    open_endpoints,
)
from atros_wbc.deploy.unitree.codec import (
    HEAD,
    LEVEL_FLAG_LOWLEVEL,
    MOTOR_MODE_SERVO,
    NUM_MOTOR_SLOTS,
    _leaves,
    crc_ok,
    decode_lowcmd,
    decode_lowstate,
    encode_lowcmd,
    encode_lowstate,
    message_crc,
)
from atros_wbc.deploy.unitree.motion import (
    RELEASE_TIMEOUT_S,
    MotionRelease,
    release_motion_service,
)
from atros_wbc.deploy.unitree.robot import Go2WRobot
from atros_wbc.deploy.unitree.sdk import SDK_VERSIONS, HardwareUnavailable, load_sdk
from atros_wbc.deploy.unitree.wire import (
    CDR_LE_HEADER,
    CrcMismatch,
    LowCmdEncoder,
    LowStateEncoder,
    WireLayout,
    lowcmd_from_wire,
    lowstate_from_wire,
    wire_layout,
)

__all__ = [
    "CDR_LE_HEADER",
    "HEAD",
    "LEVEL_FLAG_LOWLEVEL",
    "LOWCMD_TOPIC",
    "LOWSTATE_TOPIC",
    "MAX_DOMAIN_ID",
    "MOTOR_MODE_SERVO",
    "NUM_MOTOR_SLOTS",
    "RELEASE_TIMEOUT_S",
    "SDK_VERSIONS",
    "ChannelError",
    "CrcMismatch",
    "Go2WRobot",
    "HardwareUnavailable",
    "LowCmdEncoder",
    "LowStateEncoder",
    "MotionRelease",
    "SampleReader",
    "SampleWriter",
    "WireLayout",
    "_leaves",
    "channels_config",
    "close_channel",
    "crc_ok",
    "decode_lowcmd",
    "decode_lowstate",
    "encode_lowcmd",
    "encode_lowstate",
    "initialize_channels",
    "load_sdk",
    "lowcmd_from_wire",
    "lowstate_from_wire",
    "message_crc",
    "network_interfaces",
    "open_endpoints",
    "release_motion_service",
    "wire_layout",
]
