"""`tiltrack ros controller --record FILE`: what the node received and sent, as an MCAP file, for
debugging in the field.

The node hands each message to the recorder as it receives or publishes it (a reference put on
a queue: the control step neither serialises nor writes). A thread of its own serialises each
(rclpy's CDR, as DDS carries it) and writes it with its type's `ros2msg` schema
(`tiltrack.recording.mcap_file`), logged at the node's clock. The file appears, complete, when
the node stops; until then it is written beside it under a temporary name.
"""

import os
import queue
import threading
from pathlib import Path
from typing import Any

__all__ = ["NodeRecorder", "ros_type_name"]


def ros_type_name(message: Any) -> str:
    """A rclpy message's ROS 2 type name ('nav_msgs/msg/Odometry').

    Parameters
    ----------
    message : object
        An rclpy message.

    Returns
    -------
    str
    """
    return f"{type(message).__module__.split('.')[0]}/msg/{type(message).__name__}"


class NodeRecorder:
    """Records messages to an MCAP file off the caller's thread.

    Parameters
    ----------
    path : Path
        The file; its folder must exist.
    """

    def __init__(self, path: Path) -> None:
        from tiltrack.recording.mcap_file import McapRecorder

        self.path = Path(path)
        self._partial = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        self._stream = self._partial.open("wb")
        self._mcap = McapRecorder(self._stream, {})
        self._queue: queue.SimpleQueue[tuple[int, str, Any] | None] = queue.SimpleQueue()
        self.recorded = 0
        self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
        self._thread.start()

    def put(self, log_time_ns: int, topic: str, message: Any) -> None:
        """Record one message (it must not change afterwards: it is serialised later).

        Parameters
        ----------
        log_time_ns : int
            The node's clock [ns].
        topic : str
            Its full topic name.
        message : object
            An rclpy message.
        """
        self._queue.put((log_time_ns, topic, message))

    def _drain(self) -> None:
        from rclpy.serialization import serialize_message

        while (item := self._queue.get()) is not None:
            log_time, topic, message = item
            self._mcap.channel(topic, ros_type_name(message))
            self._mcap.write_cdr(log_time, topic, serialize_message(message))
            self.recorded += 1

    def close(self) -> Path:
        """Write what is queued, finish the file and give it its name.

        Returns
        -------
        Path
        """
        self._queue.put(None)
        self._thread.join()
        self._mcap.finish()
        self._stream.close()
        os.replace(self._partial, self.path)
        return self.path
