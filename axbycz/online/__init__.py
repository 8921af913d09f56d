"""Online calibration: measurements arrive one by one or in chunks, the estimate follows on
ISAM2 (``online_calibration``: :class:`OnlineCalibration`)."""
