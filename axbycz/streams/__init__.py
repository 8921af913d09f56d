"""Unsynchronized, timestamped pose streams.

* ``pose_streams``: reading streams, synchronizing them on the sensor clock, time offsets.
* ``stream_calibration``: :func:`calibrate_streams`, calibration with the clock offsets
  estimated in the graph.
"""
