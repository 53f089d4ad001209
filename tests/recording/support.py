"""The recordings read back by mcap-ros2-support's own decoder (not the writer's rosbags)."""

from collections.abc import Iterator
from pathlib import Path
from typing import Any


def decoded(path: Path) -> Iterator[tuple[str, str, int, Any]]:
    """Each message of an MCAP file: (topic, schema name, log time [ns], decoded message)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with Path(path).open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, ros_msg in reader.iter_decoded_messages(
                log_time_order=True):
            yield channel.topic, schema.name, message.log_time, ros_msg
