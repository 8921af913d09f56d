"""The ``axbycz`` command: calibrate, simulate, demo, study.

Exit codes: 0 success; 2 bad usage or bad input (the message names file, line and
column); 3 degenerate data (which unknown, which direction) or too little data for the noise
model; 4 no convergence; 5 implausible data (a noise level no sensor or arm has: a gross
mistake such as an inverted pose, named when it can be found); 6 (verify) the calibration does not
hold on the new captures; 130 interrupted (Ctrl-C).
Output files are written only by a successful run, atomically, so a failed run leaves any
existing output untouched.  A run longer than 2 s says so on stderr every 5 s (not with --quiet).

One module per command (calibrate, simulate, plan, export, study, verify; demo and batch with the parser
in main), each parse -> call the library -> report; the shared adapter is axbycz.cli.common.
"""
from __future__ import annotations

from axbycz.cli.main import build_parser, main, run

__all__ = ["main", "run", "build_parser"]
