"""Calibration from images (the ``vision`` extra: OpenCV): the pixels in the loop.

* ``targets``: calibration boards and their detection in images (:class:`Observations`).
* ``camera``: the camera's intrinsics (OpenCV's pinhole model), estimated or read, and ROS
  camera_info.
* ``pnp``: each image's target pose by PnP, with its covariance from the corners.
* ``pixel_stage``: the maximum-likelihood graph on the detected corners.
* ``image_calibration``: :func:`calibrate_from_observations`, the pose stage then the pixel stage.
* ``image_result``: its result (the calibration's, with the camera and per-image residuals).
"""
