"""The Unitree SDK2 (``unitree-sdk2py`` and ``cyclonedds``, the ``hardware`` extra), imported on
first use so that the deploy package imports without it."""

from __future__ import annotations

from types import SimpleNamespace

SDK_VERSIONS = "unitree-sdk2py-dimos==1.0.3, cyclonedds==11.0.1"


class HardwareUnavailable(ImportError):  # noqa: N818 (the name the deploy code uses)
    """The Unitree SDK2 (``unitree_sdk2py`` / ``cyclonedds``) is not installed."""


_sdk_cache: SimpleNamespace | None = None


def load_sdk() -> SimpleNamespace:
    """The SDK names the DDS backends use, imported on first call (:class:`HardwareUnavailable`
    when the SDK is absent): ``channel``, ``LowCmd_``, ``LowState_``, ``default_lowcmd``,
    ``default_lowstate``, ``crc``."""
    global _sdk_cache
    if _sdk_cache is None:
        try:
            from unitree_sdk2py.core import channel
            from unitree_sdk2py.idl.default import (
                unitree_go_msg_dds__LowCmd_,
                unitree_go_msg_dds__LowState_,
            )
            from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_, LowState_
            from unitree_sdk2py.utils.crc import CRC
        except ImportError as err:
            raise HardwareUnavailable(
                f"the Unitree SDK2 is not importable ({err}); install the hardware extra: "
                f'pip install -e ".[hardware]" ({SDK_VERSIONS})'
            ) from err
        _sdk_cache = SimpleNamespace(
            channel=channel,
            LowCmd_=LowCmd_,
            LowState_=LowState_,
            default_lowcmd=unitree_go_msg_dds__LowCmd_,
            default_lowstate=unitree_go_msg_dds__LowState_,
            crc=CRC(),  # a singleton whose __init__ reloads its C library: make it once
        )
    return _sdk_cache
