"""The robot's own motion service: releasing it before low-level control
(:func:`release_motion_service`)."""

from __future__ import annotations

import atexit
import time
from typing import Any

from atros_wbc.deploy.unitree.channels import channels_config, close_channel
from atros_wbc.deploy.unitree.sdk import SDK_VERSIONS, HardwareUnavailable

_motion_switcher: Any = None  # the process's MotionSwitcherClient, made on first use


def _close_motion_switcher() -> None:
    """Close the motion switcher client's two RPC channels (at interpreter exit)."""
    stub = getattr(_motion_switcher, "_ClientBase__stub", None)
    for name in ("_ClientStub__recvChannel", "_ClientStub__sendChannel"):
        channel = getattr(stub, name, None)
        if channel is not None:
            close_channel(channel)


def release_motion_service(
    timeout_s: float = 10.0, *, poll_s: float = 1.0, rpc_timeout_s: float = 1.0
) -> bool:
    """Release the Go2W's built-in sport / motion service; ``True`` once no mode is active.

    At power-on the robot runs Unitree's locomotion service, which itself publishes
    ``rt/lowcmd`` at 500 Hz. Two writers on that topic would interleave: the motors would
    alternate between its commands and ours. The motion switcher service releases it; this asks
    it over RPC (``CheckMode``, then ``ReleaseMode`` while a mode is active, every ``poll_s``
    [s], each call waiting up to ``rpc_timeout_s`` [s] for the reply) until ``CheckMode``
    reports no active mode (``True``) or ``timeout_s`` [s] of wall time have passed
    (``False``; also when no motion switcher answers, e.g. no robot on this domain).

    Call it after :func:`initialize_channels` (e.g. after constructing :class:`Go2WRobot`)
    and with the robot lying down: once released, nothing holds it up until our commands run.
    """
    global _motion_switcher
    if channels_config() is None:
        raise RuntimeError("initialize_channels (or Go2WRobot) first")
    try:
        from unitree_sdk2py.comm.motion_switcher.motion_switcher_client import (
            MotionSwitcherClient,
        )
    except ImportError as err:
        raise HardwareUnavailable(
            f'the Unitree SDK2 is not importable ({err}); pip install -e ".[hardware]" '
            f"({SDK_VERSIONS})"
        ) from err
    if _motion_switcher is None:
        # One per process, kept alive: its DDS reader must not be garbage-collected on a DDS
        # thread (see close_channel); its channels are closed at exit.
        _motion_switcher = MotionSwitcherClient()  # creates the RPC channels
        _motion_switcher.Init()  # registers the API ids
        atexit.register(_close_motion_switcher)
    client = _motion_switcher
    client.SetTimeout(rpc_timeout_s)
    deadline = time.perf_counter() + timeout_s
    while True:
        code, data = client.CheckMode()  # (0, {"name": active mode or "", ...}) on success
        if code == 0 and isinstance(data, dict) and not data.get("name"):
            return True
        if time.perf_counter() >= deadline:
            return False
        if code == 0:
            client.ReleaseMode()
        time.sleep(poll_s)
