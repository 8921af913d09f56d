"""The option contract: every documented option against every public entry point, as data.

A cell is ``None`` where the entry point takes the option (tests/test_option_contract.py runs
each such cell on small simulated data and checks that the option changes what it should), or
the reason it is refused: there the call raises at once (ValueError, or TypeError for a keyword
the call does not have) with a message naming the option.  ``docs/options.md`` is this table
rendered (:func:`markdown`; tests/test_docs.py holds the two equal).
"""
from __future__ import annotations

__all__ = ["ENTRY_POINTS", "CLI_COMMANDS", "OPTIONS", "CONTRACT", "IMAGE_REFUSALS", "markdown"]

#: the public calls (``calibrate(placement=...)``: several placements, robots or tools)
ENTRY_POINTS = ("calibrate", "calibrate_axxb", "calibrate_axyb", "calibrate_axby", "hand_eye", "robot_world",
                "calibrate_streams", "calibrate_joints", "calibrate(placement=...)", "calibrate_from_observations",
                "OnlineCalibration")

#: each command of the command line -> the call whose contract it follows (its options as flags:
#: guess as --guess-X..., cov_<pose> as --noise POSE=..., hold as --hold (from images
#: --hold-intrinsics), prior as --prior U=RESULT; CalibrationParams' fields are flags of their own)
CLI_COMMANDS = {"calibrate FILE": "calibrate", "hand-eye FILE": "hand_eye", "robot-world FILE": "robot_world",
                "calibrate --stream": "calibrate_streams", "calibrate JOINTS": "calibrate_joints",
                "hand-eye --images": "calibrate_from_observations"}

#: option (as the test sets it) -> what it does
OPTIONS = {
    "guess": "start from the given X, Y (, Z)",
    "scale='estimate'": "estimate the scale of B's translations",
    "time_offset=None": "streams synchronized at zero offset (no offset estimated)",
    "time_offset={...}": "streams synchronized at given offsets (seconds)",
    "offset_start": "start the offset estimation at given offsets",
    "cov_<pose> given": "the noise of the measured poses given (6x6, Pose3 tangent)",
    "noise_model='per_axis'": "B's noise one variance per axis",
    "noise_model='camera'": "B's noise in a camera's (PnP's) shape",
    "robust=None": "a Gaussian fit of every measurement",
    "robust='cauchy'": "a Cauchy m-estimate",
    "method='linear'": "the closed forms / the paper's iteration only",
    "method='fixed'": "the estimates held at the guess",
    "covariance='sandwich'": "the Huber-White covariance",
    "covariance='hac'": "the HAC (Newey-West) covariance",
    "params": "CalibrationParams (here outlier_alpha=0.5)",
    "hold": "a component held at a given value",
    "prior": "a prior on an unknown (pose, 6x6)",
    "correspondence='unknown'": "recover the pairing of the rows (runs with one arm still)",
}

_STREAMS = "a stream's clock offset: calibrate_streams only"
_PAIRING = "the pairing of rows is recovered for AXB=YCZ only (calibrate)"
_ONLINE = "OnlineCalibration is maximum likelihood on ISAM2, started from its own first calibration"
_GROUPS = "one set of unknowns only: with placement, robot or tool groups it is not supported"
#: options of the pose calls that a calibration from images refuses: option -> (the one value it
#: may have, None for none; why), read by axbycz.vision.image_calibration
IMAGE_REFUSALS = {
    "method": ("mle", "the fit on the pixels is maximum likelihood (the linear and fixed methods are the pose "
                      "calls')"),
    "scale": (None, "the board's size gives the scale (a wrong square size is named by its own test)"),
    "noise_model": (None, "B's noise comes from the corners (each image's PnP covariance), not from a model"),
    "cov_B": (None, "B is measured from the images, its noise from the corners"),
    "covariance": ("auto", "the pixel fit reports its model covariance (the pose stage's sandwich or HAC would "
                           "not describe it)"),
}
_IMAGES = {
    "scale='estimate'": IMAGE_REFUSALS["scale"][1],
    "noise_model='per_axis'": IMAGE_REFUSALS["noise_model"][1],
    "noise_model='camera'": IMAGE_REFUSALS["noise_model"][1],
    "method='linear'": IMAGE_REFUSALS["method"][1],
    "method='fixed'": IMAGE_REFUSALS["method"][1],
    "covariance='sandwich'": IMAGE_REFUSALS["covariance"][1],
    "covariance='hac'": IMAGE_REFUSALS["covariance"][1],
    "prior": "one set of unknowns from poses only (the pixel fit takes none)",
}


def _contract() -> dict:
    table: dict = {o: dict.fromkeys(ENTRY_POINTS) for o in OPTIONS}
    for o in ("time_offset=None", "time_offset={...}", "offset_start"):
        for e in ENTRY_POINTS:
            if e != "calibrate_streams":
                table[o][e] = _STREAMS
    for e in ENTRY_POINTS:
        if e != "calibrate":
            table["correspondence='unknown'"][e] = _PAIRING
    for o in ("guess", "method='linear'", "method='fixed'", "hold", "prior"):
        table[o]["OnlineCalibration"] = _ONLINE
    for o in ("method='linear'", "method='fixed'", "hold", "prior", "correspondence='unknown'"):
        table[o]["calibrate(placement=...)"] = _GROUPS
    table["method='fixed'"]["calibrate_streams"] = "the offsets are estimated: nothing can be held at a guess"
    table["cov_<pose> given"]["calibrate_joints"] = None          # cov_B; cov_A, cov_C come from the encoders
    for o, why in _IMAGES.items():
        table[o]["calibrate_from_observations"] = why
    return table


#: option -> entry point -> None (taken) or why it is refused
CONTRACT = _contract()

_NOTES = {
    ("cov_<pose> given", "calibrate_joints"): "cov_B only: the flange poses' noise comes from encoder_sigma",
    ("hold", "calibrate_from_observations"): "hold=('k3',): intrinsics held (the cell's test)",
    ("cov_<pose> given", "calibrate_from_observations"): "cov_A, cov_C; B's noise comes from the corners",
}


def markdown() -> str:
    """The contract as the table of docs/options.md."""
    head = ("# Options against entry points\n\n[Back to the README](../README.md)\n\n"
            "Generated from `axbycz.engine.option_contract` (`python docs/api_reference.py`). **yes**: the call "
            "takes the option, and tests/test_option_contract.py shows it changes what it should on small simulated "
            "data; otherwise the call refuses it at once, naming the option, for the reason given.\n\n")
    short = {e: e.replace("calibrate_from_observations", "from images").replace("calibrate(placement=...)",
                                                                                   "placement=") for e in ENTRY_POINTS}
    rows = ["| option | what | " + " | ".join(short[e] for e in ENTRY_POINTS) + " |",
            "|---|---|" + "---|" * len(ENTRY_POINTS)]
    reasons: dict = {}
    for o, what in OPTIONS.items():
        cells = []
        for e in ENTRY_POINTS:
            why = CONTRACT[o][e]
            if why is None:
                cells.append("yes" + (f" ({_NOTES[(o, e)]})" if (o, e) in _NOTES else ""))
            else:
                cells.append(f"no [{reasons.setdefault(why, len(reasons) + 1)}]")
        rows.append(f"| `{o}` | {what} | " + " | ".join(cells) + " |")
    foot = "\n".join(f"[{k}] {why}" + "  " for why, k in reasons.items())
    cli = ("\n\nThe command line follows the same table, each command its call's column (a refused flag exits 2 "
           "naming it; tests/test_option_contract.py walks every command and flag too): "
           + "; ".join(f"`axbycz {c}`: {e}" for c, e in CLI_COMMANDS.items()) + ".\n")
    return head + "\n".join(rows) + "\n\n" + foot + cli
