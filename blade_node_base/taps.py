"""A recorder composed into a node's process and fed by the node directly: `Taps`.

The plant hands the recorder in its process its own messages (and the commands it receives)
as the bytes it publishes, without a DDS delivery (:meth:`blade_ros.recorder.Recorder.local_sink`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .errors import NodeConfigError

__all__ = ["Taps", "create_local_recorder"]


def create_local_recorder(context: Any, output: str, local_topics: Sequence[str]) -> Any:
    """A `blade_ros.recorder.Recorder` writing ``output``, taking ``local_topics`` from the
    node that composes it (its other parameters from its section of the parameters file).

    Raises:
        NodeConfigError: the recorder cannot write ``output`` (one line, naming it).
    """
    from blade_ros.errors import RecorderError
    from blade_ros.recorder import create_recorder

    from .recording import admission

    try:  # the topics it subscribes to pass the nodes' checks (blade_node_base.recording)
        return create_recorder(context, {"output": output, "local_topics": list(local_topics)},
                               admission=admission)
    except (RecorderError, ValueError, ImportError, FileNotFoundError) as exc:
        raise NodeConfigError(f"parameter record_output={output!r}: {exc}") from None


class Taps:
    """The topics a composed recorder takes from its node (none until `attach`)."""

    def __init__(self) -> None:
        self.recorder: Any = None
        self._sinks: dict[str, Any] = {}

    def attach(self, recorder: Any, local_topics: Sequence[str]) -> None:
        """Hand ``recorder`` the node's messages of ``local_topics``."""
        self.recorder = recorder
        self._sinks = {n: s for n in local_topics if (s := recorder.local_sink(n)) is not None}

    def wants(self, topic: str) -> bool:
        """Whether the recorder takes ``topic`` from the node."""
        return topic in self._sinks

    def write(self, topic: str, data: bytes, t_ns: int, k: int | None) -> None:
        """Hand the recorder one message of ``topic`` (its serialized bytes, its stamp
        ``t_ns``, its step ``k`` or None), received now; nothing if it does not take it."""
        sink = self._sinks.get(topic)
        if sink is not None:
            import time

            sink.write(data, time.time_ns(), t_ns, k)
