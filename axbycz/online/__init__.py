"""Online calibration: measurements arrive one by one or in chunks, the estimate follows on
ISAM2.

* ``online_calibration``: :class:`OnlineCalibration`, the public class: it composes the parts
  below with the weights, the epochs and their spread rebuild (its docstring has the design).
* ``buffer``: the measurements added (joined once, cut into chunks) and the readiness schedule.
* ``incremental``: ISAM2 over the chunk factors and the linear summary of older ones.
* ``noise_statistics``: the running Fisher-scoring sums of the variance components.
"""
