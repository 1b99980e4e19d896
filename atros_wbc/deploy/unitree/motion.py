"""The robot's own motion service: releasing it before low-level control
(:func:`release_motion_service`)."""

from __future__ import annotations

import atexit
import contextlib
import io
import time
from dataclasses import dataclass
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


RELEASE_TIMEOUT_S = 3.0
"""How long :func:`release_motion_service` tries by default [s] (wall clock)."""


@dataclass(frozen=True)
class MotionRelease:
    """The result of :func:`release_motion_service`.

    ``released``: the motion switcher reported no active mode; ``answered``: it answered at
    least once (``False``: nothing on this interface and domain serves the motion switcher,
    e.g. no robot, or a simulator); ``mode``: the mode still active when it gave up (``""``
    when released or never answered); ``elapsed_s`` [s] of wall time; ``calls``: RPC calls
    made; ``sdk_errors``: the SDK's own "send request error" lines (requests no server
    received), silenced and counted here."""

    released: bool
    answered: bool
    mode: str
    elapsed_s: float
    calls: int
    sdk_errors: int

    def message(self) -> str:
        """One line: the result and what it means."""
        if self.released:
            return f"motion service released (no mode active) after {self.elapsed_s:.1f} s"
        if not self.answered:
            return (
                f"motion service: no answer from the motion switcher within "
                f"{self.elapsed_s:.1f} s ({self.calls} requests, none delivered): no robot "
                f"serves it on this interface and domain"
            )
        return (
            f"motion service still active in mode {self.mode!r} after {self.elapsed_s:.1f} s "
            f"of release requests"
        )


def release_motion_service(
    timeout_s: float = RELEASE_TIMEOUT_S, *, poll_s: float = 0.2, rpc_timeout_s: float = 1.0
) -> MotionRelease:
    """Release the Go2W's built-in sport / motion service (:class:`MotionRelease` says how it
    went).

    At power-on the robot runs Unitree's locomotion service, which itself publishes
    ``rt/lowcmd`` at 500 Hz. Two writers on that topic would interleave: the motors would
    alternate between its commands and ours. The motion switcher service releases it; this asks
    it over RPC (``CheckMode``, then ``ReleaseMode`` while a mode is active, every ``poll_s``
    [s], each call waiting up to ``rpc_timeout_s`` [s] for the reply, less when the deadline is
    nearer) until ``CheckMode`` reports no active mode (released) or ``timeout_s`` [s] of wall
    time have passed (not released; ``answered`` false when no motion switcher ever replied,
    e.g. no robot on this domain). The whole call takes at most about ``timeout_s`` plus the
    SDK client's one-time set-up (0.5 s). The SDK's "[ClientStub] send request error" prints
    are silenced and counted (``sdk_errors``).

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
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        if _motion_switcher is None:
            # One per process, kept alive: its DDS reader must not be garbage-collected on a
            # DDS thread (see close_channel); its channels are closed at exit.
            _motion_switcher = MotionSwitcherClient()  # creates the RPC channels
            _motion_switcher.Init()  # registers the API ids
            atexit.register(_close_motion_switcher)
        client = _motion_switcher
        start = time.perf_counter()
        deadline = start + timeout_s
        answered, mode, calls = False, "", 0
        released = False
        while True:
            client.SetTimeout(max(0.05, min(rpc_timeout_s, deadline - time.perf_counter())))
            code, data = client.CheckMode()  # (0, {"name": active mode or "", ...}) on success
            calls += 1
            if code == 0 and isinstance(data, dict):
                answered = True
                mode = str(data.get("name") or "")
                if not mode:
                    released = True
                    break
            if time.perf_counter() >= deadline:
                break
            if code == 0:
                client.ReleaseMode()
                calls += 1
            time.sleep(max(0.0, min(poll_s, deadline - time.perf_counter())))
    return MotionRelease(
        released=released,
        answered=answered,
        mode="" if released else mode,
        elapsed_s=time.perf_counter() - start,
        calls=calls,
        sdk_errors=printed.getvalue().count("send request error"),
    )
