"""The robot's DDS topics and the channels that carry them: one domain participant per process
(:func:`initialize_channels`), writers and keep-last-1 readers of serialized samples
(:func:`open_endpoints`), and closing a channel without deadlocking a listener
(:func:`close_channel`)."""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any

from atros_wbc.deploy.unitree.sdk import load_sdk

LOWCMD_TOPIC = "rt/lowcmd"
LOWSTATE_TOPIC = "rt/lowstate"

MAX_DOMAIN_ID = 232
"""The largest DDS domain id (the RTPS port mapping's limit; cyclonedds refuses more)."""

_channels_lock = threading.Lock()
_channels_config: tuple[int, str | None] | None = None


class ChannelError(RuntimeError):
    """DDS could not start as asked: a network interface this machine does not have, a domain
    id out of range, or cyclonedds refusing the configuration. The message is one line."""


def network_interfaces() -> list[str]:
    """The names of this machine's network interfaces (``socket.if_nameindex``)."""
    return [name for _, name in socket.if_nameindex()]


def initialize_channels(domain: int, interface: str | None) -> None:
    """Initialize the SDK's DDS channel factory for this process, once.

    ``domain`` is the DDS domain id (the Go2 uses 0; pick another for a local sim bridge so a
    robot on the network cannot hear it); ``interface`` the network interface cyclonedds binds
    to (``"eth0"``, ``"enp3s0"``, ``"lo"`` for loopback only; ``None`` lets cyclonedds choose).
    The SDK keeps one participant per process and silently ignores later initializations, so a
    repeated call with the same arguments is a no-op and one with different arguments raises
    :class:`RuntimeError` (it would otherwise talk on the first call's domain).

    A domain outside ``0..MAX_DOMAIN_ID``, an interface this machine does not have (checked
    first: the SDK would only say "channel factory init error") and any failure of the SDK's
    initialization raise :class:`ChannelError`, one line naming the problem.
    """
    global _channels_config
    requested = (int(domain), interface)
    if not 0 <= requested[0] <= MAX_DOMAIN_ID:
        raise ChannelError(f"DDS domain {domain} is out of range (0..{MAX_DOMAIN_ID})")
    if interface is not None and interface not in (names := network_interfaces()):
        raise ChannelError(
            f"network interface {interface!r} does not exist on this machine (it has: "
            f"{', '.join(names)})"
        )
    with _channels_lock:
        if _channels_config is not None:
            if _channels_config != requested:
                raise RuntimeError(
                    f"DDS channels already initialized in this process for domain "
                    f"{_channels_config[0]}, interface {_channels_config[1]!r}; cannot switch "
                    f"to domain {requested[0]}, interface {requested[1]!r} (one participant "
                    f"per process: run the other side in its own process)"
                )
            return
        channel = load_sdk().channel
        if getattr(channel.ChannelFactory, "_ChannelFactory__initialized", False):
            raise RuntimeError(
                "the SDK's ChannelFactory was initialized outside atros_wbc (domain and "
                "interface unknown); call atros_wbc.deploy.unitree.initialize_channels instead "
                "of ChannelFactoryInitialize"
            )
        try:
            channel.ChannelFactoryInitialize(requested[0], interface)
        except Exception as exc:  # the SDK raises a bare Exception("channel factory init error.")
            raise ChannelError(
                f"DDS did not start on interface {interface!r}, domain {requested[0]}: "
                f"{str(exc).strip() or type(exc).__name__}"
            ) from exc
        _channels_config = requested


def channels_config() -> tuple[int, str | None] | None:
    """``(domain, interface)`` this process's channels were initialized with, or ``None``."""
    return _channels_config


def open_endpoints(
    publish: tuple[str, type], subscribe: tuple[str, type], handler: Callable[[bytes], Any]
) -> tuple[SampleWriter, SampleReader]:
    """A :class:`SampleWriter` for ``publish = (topic, message type)`` and a
    :class:`SampleReader` for ``subscribe`` that calls ``handler(data)`` with each sample's
    serialized bytes on a DDS thread, both on the participant of :func:`initialize_channels`
    (the SDK's). They carry the bytes the SDK's ``ChannelPublisher`` / ``ChannelSubscriber``
    would (the same topics, types and QoS; keep-last 1 on the reader), without building or
    serializing IDL objects in Python."""
    return SampleWriter(*publish), SampleReader(*subscribe, handler)


def close_channel(endpoint: Any) -> None:
    """Close an SDK ``ChannelPublisher`` / ``ChannelSubscriber`` (or bare ``Channel``) now.

    cyclonedds deletes a DDS entity when its Python object is destroyed, and deleting an
    entity from inside a listener callback deadlocks (the cyclonedds ``Listener`` docstring
    warns of it). The SDK's own ``Close()`` only drops its reference: the reader, kept in a
    reference cycle by its listener, is then deleted by the garbage collector on whichever
    thread next collects, often a DDS receive thread inside a callback, which hangs the
    process. So this detaches the reader's listener, then deletes the reader or writer and
    its topic explicitly (``dds_delete`` waits for a callback still running) and unregisters
    them (their later ``__del__`` is a no-op). It reaches into the internals of the pinned
    SDK version; for another layout it falls back to the SDK's ``Close()``.
    """
    if isinstance(endpoint, _SampleEndpoint):
        endpoint.close()
        return
    channel = next(
        (
            c
            for c in (
                getattr(endpoint, "_ChannelSubscriber__channel", None),
                getattr(endpoint, "_ChannelPublisher__channel", None),
                endpoint if hasattr(endpoint, "_Channel__topic") else None,  # a bare Channel
            )
            if c is not None
        ),
        None,
    )
    if channel is None:
        endpoint.Close()
        return
    reader = getattr(getattr(channel, "_Channel__reader", None), "_Reader__reader", None)
    writer = getattr(getattr(channel, "_Channel__writer", None), "_Writer__writer", None)
    topic = getattr(channel, "_Channel__topic", None)
    if reader is None and writer is None:
        endpoint.Close()
        return
    if reader is not None:
        reader.set_listener(None)
    _delete_entities(reader, writer, topic)


class _SampleEndpoint:
    """A DDS reader or writer of serialized samples on the SDK's participant (see
    :func:`open_endpoints`); :meth:`close` deletes its entities on the calling thread."""

    def __init__(self, topic_name: str, message_type: type) -> None:
        from cyclonedds.topic import Topic

        participant = load_sdk().channel.ChannelFactory._ChannelFactory__participant
        if participant is None:
            raise RuntimeError("initialize_channels first")
        self.topic_name = topic_name
        self._participant = participant
        self._topic = Topic(participant, topic_name, message_type)  # the SDK's QoS: defaults
        self._entity: Any = None
        self._closed = False

    def close(self) -> None:
        """Detach the listener (a reader's), then delete the reader or writer and its topic
        (``dds_delete`` waits for a callback still running); idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._entity is not None and hasattr(self._entity, "set_listener"):
            self._entity.set_listener(None)
        _delete_entities(self._entity, self._topic)


class SampleWriter(_SampleEndpoint):
    """Writes serialized samples (:class:`LowCmdEncoder`, :class:`LowStateEncoder`) as they
    are: no IDL object, no Python serializer. The writer QoS is the SDK's (defaults)."""

    def __init__(self, topic_name: str, message_type: type) -> None:
        from cyclonedds._clayer import ddspy_write
        from cyclonedds.pub import DataWriter

        super().__init__(topic_name, message_type)
        self._write = ddspy_write
        self._entity = DataWriter(self._participant, self._topic)

    def write(self, data: bytes) -> bool:
        """Publish the serialized sample ``data`` (header included, a multiple of 4 bytes);
        ``False`` when DDS refuses it or the writer is closed."""
        if self._closed:
            return False
        return self._write(self._entity._ref, data) >= 0


class SampleReader(_SampleEndpoint):
    """Calls ``handler(data)`` with each received sample's bytes (header included) on a DDS
    thread. History keep-last 1: a handler that falls behind gets the newest sample, never a
    backlog, and each sample is handed over (and decoded) once."""

    def __init__(self, topic_name: str, message_type: type, handler: Callable[[bytes], Any]):
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, Listener, SampleState, ViewState
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import DataReader

        super().__init__(topic_name, message_type)
        self._handler = handler
        self._take = ddspy_take
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self._entity = DataReader(
            self._participant,
            self._topic,
            Qos(Policy.History.KeepLast(1)),
            Listener(on_data_available=self._on_data_available),
        )

    def _on_data_available(self, reader: Any) -> None:
        if reader is None:  # a sample arrived while the reader was being created: it is not
            return  # registered yet; the sample stays (keep-last 1) for the next callback
        taken = self._take(reader._ref, self._mask, 1)
        if isinstance(taken, int):  # a DDS error code: nothing to hand over
            return
        for data, info in taken:
            if info.valid_data:
                self._handler(data)


def _delete_entities(*entities: Any) -> None:
    """Delete cyclonedds entities now, on this thread, and unregister them (their later
    ``__del__`` is a no-op); ``None`` entries are skipped."""
    for entity in entities:
        if entity is not None and entity._ref in entity._entities:
            ref = entity._ref
            entity._delete(ref)  # dds_delete: waits for a callback still running
            entity._entities.pop(ref, None)
