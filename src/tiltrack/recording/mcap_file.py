"""MCAP files of ROS 2 messages: the `mcap` library's writer, the messages' CDR and `ros2msg`
schemas from `rosbags` (`tiltrack.recording.messages`).

An MCAP file opens in Foxglove and PlotJuggler, and `ros2 bag`, `rosbags` and
`mcap-ros2-support` read it without ROS installed. Each topic is one channel with the schema of
its type; each message is logged at its time and published at the same time.
"""

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

from tiltrack.recording.messages import message_definition, serialize

__all__ = ["McapRecorder", "write_mcap"]

PROFILE = "ros2"
"""The MCAP profile of ROS 2 recordings."""


class McapRecorder:
    """Writes messages of known topics into an open binary file as MCAP.

    Parameters
    ----------
    stream : binary file
        Written from its current position; the recorder neither opens nor closes it.
    topics : mapping of str to str
        Each topic's message type ('nav_msgs/msg/Odometry'): a channel each, registered
        before the first message.
    metadata : mapping of str to mapping, optional
        MCAP metadata records: name -> {key: text} (a run's scenario).
    """

    def __init__(self, stream: BinaryIO, topics: Mapping[str, str],
                 metadata: Mapping[str, Mapping[str, str]] | None = None) -> None:
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="tiltrack")
        for name, record in (metadata or {}).items():
            self._writer.add_metadata(name, dict(record))
        self._schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        for topic, typename in topics.items():
            self.channel(topic, typename)
        self._sequence = 0

    def channel(self, topic: str, typename: str) -> int:
        """A topic's channel, registered (with its type's schema) on first use.

        Parameters
        ----------
        topic : str
        typename : str
            Its message type ('nav_msgs/msg/Odometry').

        Returns
        -------
        int
            The channel's id.
        """
        if topic not in self.channels:
            if typename not in self._schemas:
                self._schemas[typename] = self._writer.register_schema(
                    name=typename, encoding="ros2msg",
                    data=message_definition(typename).encode())
            self.channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[typename])
        return self.channels[topic]

    def write(self, log_time_ns: int, topic: str, message: Any) -> None:
        """Log one message.

        Parameters
        ----------
        log_time_ns : int
            Its time [ns].
        topic : str
            One of the recorder's topics.
        message : object
            A `tiltrack.recording.messages.build` message of the topic's type.
        """
        self.write_cdr(log_time_ns, topic, serialize(message))

    def write_cdr(self, log_time_ns: int, topic: str, data: bytes) -> None:
        """Log one message already serialised (CDR), on a registered topic (`channel`).

        Parameters
        ----------
        log_time_ns : int
            Its time [ns].
        topic : str
        data : bytes
        """
        self._sequence += 1
        self._writer.add_message(channel_id=self.channels[topic], log_time=log_time_ns,
                                 publish_time=log_time_ns, data=data, sequence=self._sequence)

    def finish(self) -> None:
        """Write the summary and the footer (the file is complete only after it)."""
        self._writer.finish()  # type: ignore[no-untyped-call]


def write_mcap(path: str | Path, topics: Mapping[str, str],
               messages: Iterable[tuple[int, str, Any]],
               metadata: Mapping[str, Mapping[str, str]] | None = None) -> None:
    """Write messages as one MCAP file.

    Parameters
    ----------
    path : str or Path
        The file (the caller makes it atomic: `tiltrack.io.write_atomically`).
    topics : mapping of str to str
        Topic -> message type.
    messages : iterable of (int, str, object)
        (log time [ns], topic, message), in time order.
    metadata : mapping of str to mapping, optional
        MCAP metadata records (`McapRecorder`).
    """
    with Path(path).open("wb") as stream:
        recorder = McapRecorder(stream, topics, metadata)
        for log_time, topic, message in messages:
            recorder.write(log_time, topic, message)
        recorder.finish()
