"""Recordings the robotics tools read (the `recording` extra): a run as ROS 2 messages in an
MCAP file, which Foxglove, PlotJuggler, `ros2 bag`, `rosbags` and `mcap-ros2-support` open
without ROS installed.

- `tiltrack.recording.messages`: ROS 2 messages built, serialised (CDR) and described
  (`ros2msg` schemas) by `rosbags`' type store.
- `tiltrack.recording.mcap_file`: the MCAP writer (the `mcap` library's).
- `tiltrack.recording.run`: a simulated run's messages, topic by topic (`tiltrack run --mcap`).
- `tiltrack.recording.replay`: a recording (an MCAP file, a rosbag2 folder) replayed through the
  controller (`tiltrack live --source RECORDING`).
- `tiltrack.recording.images`: camera frames out of `sensor_msgs/Image` and `CompressedImage`
  (the ROS nodes' too).
"""
