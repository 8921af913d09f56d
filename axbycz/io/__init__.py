"""Files in and out: measurement files (CSV, JSON; their dialects and Euler readings), result
files, truth files of simulated data, and exports to the formats robots read.

* ``pose_files``: reading measurement files into poses (:func:`load_dataset`), atomic writes.
* ``csv_dialect``: the rows of a CSV file as its writer meant them (encoding, delimiter, decimal).
* ``euler_sequence``: which Euler sequence a file's angles were written in, by the loop's fit.
* ``result_files``: the on-disk schema of a result (JSON, YAML) and reading it back.
* ``truth_files``: the true X, Y, Z beside a simulated data file.
* ``robot_exports``: a calibrated transform as URDF, ROS 2, tf2, easy_handeye, OpenCV YAML.

These modules read and write; they estimate nothing (the engine does) and know no camera
(axbycz.vision does).
"""
