"""Human-readable reports of calibration results (text; plots are in axbycz.report.plots).

Translations in millimetres, rotations as axis-angle in degrees and as a quaternion
(x, y, z, w); uncertainties 1-sigma and 3-sigma per axis of GTSAM's Pose3 tangent at the
estimate (right perturbation: rotation about the unknown's own axes, translation along them).
"""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.findings import in_words
from axbycz.engine.metrics import nees, pose_errors
from axbycz.result import COVARIANCE_CONVENTION, ROLE_OF, CalibrationResult, frames_of, verdict
from axbycz.engine.stats import p_text

__all__ = ["format_pose", "format_report", "format_errors"]

#: A noise component with a smaller sigma (rad or m) sits at its floor: shown as not resolved.
UNRESOLVED_SIGMA = 1e-9
#: Lists in a report (outliers) show this many entries, then a count.
MAX_LISTED = 20

_NAMES = {"X": "X  flange1 -> sensor", "Y": "Y  base1 -> base2", "Z": "Z  flange2 -> tool"}
def _vec(v, fmt: str = "{:+9.3f}") -> str:
    return "[" + ", ".join(fmt.format(x) for x in v) + "]"


def format_pose(name: str, pose: gtsam.Pose3, cov: np.ndarray | None = None, label: str | None = None) -> str:
    """A few lines: translation (mm), axis-angle (deg), quaternion, and their sigmas."""
    T = pose.matrix()
    w = gtsam.Rot3.Logmap(pose.rotation())
    angle = np.linalg.norm(w)
    axis = w / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
    q = pose.rotation().toQuaternion()
    lines = [label or f"{_NAMES.get(name, name)}",
             f"   translation (mm)  {_vec(1e3 * T[:3, 3])}",
             f"   rotation          {np.degrees(angle):.4f} deg about {_vec(axis, '{:+.4f}')}",
             f"   quaternion xyzw   {_vec([q.x(), q.y(), q.z(), q.w()], '{:+.6f}')}"]  # type: ignore[attr-defined]
    if cov is not None:
        s = np.sqrt(np.diag(cov))
        lines += [f"   1-sigma trans (mm) {_vec(1e3 * s[3:], '{:8.3f}')}   3-sigma {_vec(3e3 * s[3:], '{:8.3f}')}",
                  f"   1-sigma rot (deg)  {_vec(np.degrees(s[:3]), '{:8.4f}')}   3-sigma "
                  f"{_vec(np.degrees(3 * s[:3]), '{:8.4f}')}   (about the unknown's own x, y, z)"]
    return "\n".join(lines)


def format_errors(result: CalibrationResult, truth: dict) -> str:
    """Errors against known truth (the seed paper's eq. 28) and in units of the reported sigma."""
    lines = ["Errors against the truth:"]
    for name in result.unknowns:
        rot, trans = pose_errors(result.estimates[name], truth[name])
        extra = ""
        if result.joint_cov is not None:
            extra = f"   NEES {nees(result.estimates[name], truth[name], result.covariance(name)):.2f} (6 dof)"
        lines.append(f"   {name}: {np.degrees(rot):.5f} deg, {1e3 * trans:.4f} mm{extra}")
    return "\n".join(lines)


def _noise_lines(result: CalibrationResult) -> list:
    """The noise model: given (chi2 test) and/or estimated components, adequacy, outlier rule."""
    nz = result.noise
    out = []
    if nz.source == "given":
        out.append(f"   noise: given; chi2 = {nz.chi2:.1f} on {nz.dof} dof (p {p_text(nz.p_value)})")
    else:
        out.append(f"   noise: {nz.source} ({nz.estimated_pose}; {nz.model}, REML from the residuals), 1-sigma:")
        for c in nz.components:
            val, unit = ((np.degrees(c["sigma"]), "deg") if c["kind"] == "rotation" else (1e3 * c["sigma"], "mm"))
            pooled = "   (pooled: not separable, root-sum-square)" if c["pooled"] else ""
            if c["sigma"] < UNRESOLVED_SIGMA:
                # an estimate at its floor: the data show no noise of this pose beyond the others'
                out.append(f"      {c['name']:<14s} ~0 {unit} (not resolved: the residuals hold no noise of "
                           f"its own beyond the other components'){pooled}")
                continue
            se = c["sigma_se"]
            se_txt = "" if not np.isfinite(se) else (f" +- {np.degrees(se):.2g}" if c["kind"] == "rotation"
                                                     else f" +- {1e3 * se:.2g}")
            out.append(f"      {c['name']:<14s} {val:.4g}{se_txt} {unit}{pooled}")
    ad = nz.adequacy or {}
    if ad.get("p_value") is not None and np.isfinite(ad.get("p_value", np.nan)):
        out.append(f"   noise model adequacy: {ad['test']}: {ad['statistic']:.1f} on {ad['dof']} dof "
                   f"(p {p_text(ad['p_value'])})")
    st = result.diagnostics.serial_test or {}
    if st.get("p_value") is not None and np.isfinite(st.get("p_value", np.nan)):
        band = f"; HAC bandwidth {st['bandwidth']:.3g} samples" if st.get("bandwidth") is not None else ""
        out.append(f"   residuals in time order: {st['test']}: {st['statistic']:.1f} on {st['dof']} dof "
                   f"(p {p_text(st['p_value'])}; lag-1 autocorrelation up to {max(st['rho'], key=abs):.2g}{band})")
    kind = result.diagnostics.covariance
    if kind:
        infl = result.diagnostics.covariance_inflation
        extra = f"; sandwich / model variance, mean over directions: {infl:.3g}" if infl is not None else ""
        out.append(f"   covariance: {kind}{extra}")
    if nz.outlier_threshold is not None:
        out.append(f"   outlier threshold: whitened norm > {nz.outlier_threshold:.3g} ({nz.outlier_rule})")
    return out


def format_report(result: CalibrationResult, *, source: str = "", first_line: int | None = None,
                  truth: dict | None = None, lines=None, audience: str = "python", details: bool = False,
                  frame_names: dict | None = None) -> str:
    """The text report: the verdict first, then each estimate with its uncertainty, the
    residuals, the notes and warnings; with ``details`` the statistics under a "Details"
    heading (method, initialization, convergence, every noise component, the adequacy test, the
    covariance kind and convention, the outlier rule: docs/python.md explains each).

    first_line: file line of measurement 0, to print outliers as file lines; lines: the file
    line of every measurement (takes precedence: blank lines in a file shift the numbers);
    audience: "python" or "cli", whose words the notes' and warnings' fixes are in
    (axbycz.findings: keyword arguments or flags); frame_names: role -> the user's frame name
    (``--frames``; axbycz.io.robot_exports.parse_frames), shown beside each unknown's roles.
    """
    n = len(result.residuals.whitened)
    noise = "noise given" if result.noise.source == "given" else f"noise {result.noise.source}"
    out = [f"axbycz {result.problem} calibration" + (f" of {source}" if source else ""),
           verdict_line(result, audience), "",
           f"   {n} measurements; {'converged' if result.converged else 'NOT converged'}; {noise}", ""]
    for name in result.unknowns:
        cov = result.covariance(name) if result.joint_cov is not None else None
        out.append(format_pose(name, result.estimates[name], cov, _label(result, name, frame_names)))
    if result.scale is not None:
        sig = result.scale_sigma
        out.append(f"scale of B's translations (estimated)\n   s = {result.scale:.6g}"
                   + (f" +- {sig:.3g} (1-sigma; 3-sigma {3 * sig:.3g})" if sig is not None else ""))
    out += _time_offset_lines(result)
    if result.joint_cov is None:
        out.append("   (no covariance: the linear method has no noise model)")
    res = result.residuals.summary()
    out += ["", "Residuals per measurement:",
            f"   rotation    RMS {res['rotation_deg']['rms']:.4g} deg, max {res['rotation_deg']['max']:.4g} deg",
            f"   translation RMS {res['translation_mm']['rms']:.4g} mm, max {res['translation_mm']['max']:.4g} mm",
            _outlier_line(result, first_line, lines)]
    out += _closing(result, truth, audience)
    if details:
        out += ["", "Details:"] + _detail_lines(result, res)
    else:
        out += ["", f"(the statistics: {'--details' if audience == 'cli' else 'format_report(r, details=True)'})"]
    return "\n".join(out)


def _label(result: CalibrationResult, name: str, frame_names: dict | None) -> str | None:
    """``X  flange1 -> sensor`` and, where ``--frames`` named them otherwise, ``(tool0 -> camera)``."""
    parent, child = frames_of(result).get(name, (None, None))
    if not parent:
        return None
    label = f"{name}  {parent} -> {child}"
    if frame_names:
        roles = tuple(ROLE_OF.get(r, r) for r in (parent, child))
        named = tuple(frame_names.get(r, r) for r in roles)
        if named != roles:
            label += f"  ({named[0]} -> {named[1]})"
    return label



def _time_offset_lines(result: CalibrationResult) -> list:
    if not result.time_offsets:
        return []
    out = ["time offsets (s added to each robot stream's stamps to put them on the sensor clock)"]
    for k, v in result.time_offsets.items():
        sig = v.get("sigma")
        value = (f"{v['value']:+.6f} s" if abs(v["value"]) >= 1 else f"{1e3 * v['value']:+.3f} ms")
        out.append(f"   {k}: {value}" + (f" +- {1e3 * sig:.3f} ms (1-sigma)" if sig else " (given)"))
    if result.sync:
        dropped = ", ".join(f"{k} {n}" for k, n in result.sync["dropped"].items())
        out.append(f"   {result.sync['measurements']} of {result.sync['reference_samples']} sensor samples "
                   f"matched (dropped, no robot sample within the gap limit: {dropped})")
    return out


def _outlier_line(result: CalibrationResult, first_line: int | None, lines) -> str:
    if not len(result.outliers):
        return "   no outliers flagged"
    line = (lambda i: int(lines[i])) if lines is not None else \
        ((lambda i: first_line + i) if first_line else (lambda i: None))
    where = ", ".join(
        (f"line {line(i)} (#{i})" if line(i) is not None else f"#{i}") + f" ({result.residuals.whitened[i]:.1f})"
        for i in result.outliers[:MAX_LISTED])
    if len(result.outliers) > MAX_LISTED:
        where += f" and {len(result.outliers) - MAX_LISTED} more (all in the result file)"
    used = result.diagnostics.used
    left = used is not None and not np.any(np.asarray(used)[result.outliers])
    return (f"   {len(result.outliers)} flagged outlier(s) (whitened norm)"
            f"{', left out of the fit' if left else ''}: {where}")


def _detail_lines(result: CalibrationResult, res: dict) -> list:
    out = [f"   method {result.method}, initialization {result.initialization.method}"
           f" (rotation misfit {result.initialization.rotation_rms_deg:.3g} deg RMS)",
           f"   {'converged' if result.converged else 'NOT converged'} after {result.iterations} iterations,"
           f" cost {result.cost:.6g}"]
    out += _noise_lines(result)
    if result.joint_cov is not None:
        out.append(f"   covariance: {COVARIANCE_CONVENTION}")
    out.append(f"   whitened residuals RMS {res['whitened']['rms']:.3g}, max {res['whitened']['max']:.3g}"
               f" (about sqrt(6) = 2.45 expected)")
    return out


def verdict_line(result: CalibrationResult, audience: str = "python") -> str:
    """``Verdict: X known to 0.64 mm / 0.056 deg, Y to ... (3-sigma, worst direction); data OK`` or
    ``check:`` and the first warning (axbycz.result.verdict)."""
    v = verdict(result)
    known = [f"{k} to {b['trans_mm']:.2g} mm / {b['rot_deg']:.2g} deg" for k, b in v["unknowns"].items()
             if b["trans_mm"] is not None]
    if known:
        known[0] = known[0].replace(" to ", " known to ", 1)
    head = f"Verdict: {', '.join(known) + ' (3-sigma, worst direction)' if known else 'no covariance'}; "
    if v["data_ok"]:
        return head + "data OK"
    more = f" (and {v['warnings'] - 1} more warning(s) below)" if v["warnings"] > 1 else ""
    return head + "check: " + in_words(v["first_warning"], audience) + more


def _closing(result, truth: dict | None, audience: str = "python") -> list:
    """The notes, the warnings (in ``audience``'s words) and the errors against a truth: the
    end of every report."""
    out = []
    if result.notes:
        out += ["", "Notes:"] + [f"   - {in_words(w, audience)}" for w in result.notes]
    if result.warnings:
        out += ["", "Warnings:"] + [f"   - {in_words(w, audience)}" for w in result.warnings]
    if truth is not None:
        out += ["", format_errors(result, truth)]
    return out


def format_image_report(result, *, source: str = "", truth: dict | None = None, audience: str = "python",
                        details: bool = False) -> str:
    """The text report of a calibration from images (axbycz.vision.image_calibration.ImageCalibrationResult):
    the unknowns and the camera with their 1-sigma, the pixel fit, the images left out (``audience``:
    as :func:`format_report`); with ``details`` the pose stage's statistics (each image's PnP
    pose through the pose engine: its noise components and tests) under "Details:"."""
    from axbycz.factors.reprojection import INTRINSICS

    out = [f"axbycz {result.problem} calibration from images" + (f" of {source}" if source else ""),
           verdict_line(result, audience), "",
           f"   {len(result.images)} images used, corners' noise {result.pixel_sigma:.3f} px (estimated), "
           f"reprojection RMS {result.rms:.3f} px"]
    for arm, S in result.arm_covariances.items():
        s = np.sqrt(np.diag(S))
        out.append(f"   arm pose {arm} noise (1-sigma): {np.degrees(s[:3].mean()):.3g} deg, "
                   f"{1e3 * s[3:].mean():.3g} mm")
    out.append("")
    for name in result.unknowns:
        parent, child = frames_of(result).get(name, (None, None))
        out.append(format_pose(name, result.estimates[name], result.covariance(name),
                               f"{name}  {parent} -> {child}" if parent else None))
    cam = result.camera
    est = result.intrinsics == "estimate"
    sig = result.camera_sigmas() if est else {}
    out.append(f"camera ({'estimated' if est else 'fixed, as given'})" +
               (f", {cam.size[0]}x{cam.size[1]} px" if cam.size else ""))
    vals = cam.params
    out.append("   " + ", ".join(f"{n} {v:.6g}" + (f" +- {sig[n]:.2g}" if est else "")
                                 for n, v in zip(INTRINSICS, vals)))
    out.append(f"   covariance: {COVARIANCE_CONVENTION}; camera: 9x9 in that order (px for fx..cy)")
    worst = sorted(result.image_rms.items(), key=lambda kv: -kv[1])[:5]
    out += ["", "Reprojection per image (RMS, px), the worst: " + ", ".join(f"{k} {v:.3f}" for k, v in worst)]
    if result.outlier_images:
        out.append(f"   images left out: {', '.join(result.outlier_images[:MAX_LISTED])}")
    if result.outlier_corners:
        out.append(f"   corners left out: {sum(len(v) for v in result.outlier_corners.values())} in "
                   f"{len(result.outlier_corners)} image(s)")
    out += _closing(result, truth, audience)
    if details and getattr(result, "pose_result", None) is not None:
        out += ["", "Details (the pose stage, on each image's PnP pose):"] + _noise_lines(result.pose_result)
    return "\n".join(out)
