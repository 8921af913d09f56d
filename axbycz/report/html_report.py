"""A calibration's report as one self-contained HTML page: the verdict, the findings with their
fixes, a rotatable 3D view of the frames and the captured poses, the residuals per record with
the outliers marked, each unknown's uncertainty and the noise components.

The page reads a result as written to a result file (the dict of
:func:`axbycz.io.result_files.result_to_dict`): ``axbycz calibrate --report`` draws it with the
findings in the command line's words and, for images, the worst images' corners;
``axbycz report RESULT.json`` from the file alone (the findings as stored); the measured poses (``poses``: "A", "B", "C" as
(N, 4, 4), metres) add the captured poses to the 3D view.  Everything is inline (SVG, one
script, no fonts or libraries fetched): the file opens offline.  The script marks the page for
tests: ``body[data-ready]`` once drawn, ``body[data-errors]`` with any script error, and each
figure's box in ``data-box`` (CSS pixels); ``#yaw=0.7&pitch=0.45&zoom=1`` in the address sets
the 3D view's first angles (radians).
"""
from __future__ import annotations

import html
import json

import numpy as np

__all__ = ["html_report", "scene_of", "worst_images"]

#: colours of the scene's point sets and of the residual chart
_COLOURS = {"flange": "#555555", "sensor": "#1f77b4", "flange2": "#ff7f0e", "tool": "#9467bd",
            "seen": "#2ca02c", "outlier": "#d62728"}


def _pose(data: dict, name: str) -> np.ndarray | None:
    entry = data.get(name)
    return np.asarray(entry["matrix"], dtype=float) if isinstance(entry, dict) and "matrix" in entry else None


def _label(data: dict, name: str, role: int, default: str) -> str:
    """The frame name (``--frames``, else the role) of ``name``'s parent (role 0) or child (1)."""
    entry = data.get(name)
    if not isinstance(entry, dict):
        return default
    key = ("parent", "child")[role]
    return str(entry.get(f"{key}_frame", entry.get(key, default)))


def scene_of(data: dict, poses: dict | None = None) -> dict:
    """The 3D view's content in the frame of Y's parent (the base of arm 1; metres): ``frames``
    (name -> 4x4 as nested lists: the fixed ones), ``records`` (name -> (n, 4, 4) lists: the
    frames that move with each record, one drawn at a time) and ``points`` (set name -> (n, 3)
    lists): the flange at each A_i, X's child at A_i X, arm 2's flange at Y C_i and Z's child at
    Y C_i Z, and the target as the sensor saw it (A_i X B_i, or Y B_i for a fixed sensor)."""
    X, Y, Z = (_pose(data, k) for k in ("X", "Y", "Z"))
    base = _label(data, "Y", 0, _label(data, "X", 0, "base").replace("flange", "base"))
    frames = {base: np.eye(4)}
    if Y is not None:
        frames[_label(data, "Y", 1, "Y")] = Y
    points: dict = {}
    records: dict = {}
    poses = poses or {}
    A, B, C = (None if poses.get(k) is None else np.asarray(poses[k], dtype=float) for k in ("A", "B", "C"))
    if A is not None and A.ndim == 3 and data.get("problem") != "AX=XB":
        records[_label(data, "X", 0, "flange")] = A
        points["flange"] = A[:, :3, 3]
        if X is not None:
            AX = A @ X
            records[_label(data, "X", 1, "X")] = AX
            points["sensor"] = AX[:, :3, 3]
            if B is not None and Y is not None:
                fixed = (data.get("X") or {}).get("child") == "target"   # a fixed sensor: Y is base -> sensor
                # AX=YB's B is the sensor in the target frame, the others' the target in the sensor's
                seen = Y @ B if fixed else (AX @ np.linalg.inv(B) if data.get("problem") == "AX=YB" else AX @ B)
                points["seen"] = seen[:, :3, 3]
    if C is not None and Y is not None and Z is not None:
        YC = Y @ C
        records[_label(data, "Z", 0, "flange2")] = YC
        records[_label(data, "Z", 1, "Z")] = YC @ Z
        points["flange2"] = YC[:, :3, 3]
        points["tool"] = (YC @ Z)[:, :3, 3]
    return {"frames": {k: np.asarray(v).tolist() for k, v in frames.items()},
            "records": {k: np.round(np.asarray(v), 9).tolist() for k, v in records.items()},
            "points": {k: np.asarray(v).tolist() for k, v in points.items()},
            "colours": _COLOURS}


def _esc(text) -> str:
    return html.escape(str(text), quote=True)


def _findings(data: dict) -> str:
    """The warnings (each says what to do) and the notes, as stored in the result."""
    out = []
    for kind in ("warnings", "notes"):
        items = data.get(kind) or []
        if items:
            out.append(f"<h3>{kind.capitalize()}</h3><ul class='{kind}'>"
                       + "".join(f"<li>{_esc(w)}</li>" for w in items) + "</ul>")
    return "".join(out) or "<p>No warnings and no notes.</p>"


def _verdict(data: dict) -> str:
    v = data.get("verdict") or {}
    rows = "".join(f"<tr><td>{_esc(k)}</td><td>{_esc(_label(data, k, 0, ''))} &rarr; {_esc(_label(data, k, 1, ''))}"
                   f"</td><td>{_num(b.get('trans_mm'))} mm</td><td>{_num(b.get('rot_deg'))} deg</td></tr>"
                   for k, b in (v.get("unknowns") or {}).items())
    ok = v.get("data_ok")
    state = ("<p class='ok'>Data OK</p>" if ok else
             f"<p class='check'>Check: {_esc(v.get('first_warning') or 'see the warnings')}</p>")
    return (f"{state}<table><tr><th>unknown</th><th>frames</th><th>3-sigma translation</th>"
            f"<th>3-sigma rotation</th></tr>{rows}</table>"
            "<p class='small'>Worst direction of each unknown's covariance, 3 sigma.</p>")


def _num(v, fmt: str = "{:.3g}") -> str:
    return "n/a" if v is None else fmt.format(v)


def _residual_chart(data: dict, width: int = 760, height: int = 220) -> str:
    """SVG: the whitened residual norm of every record, the outlier threshold dashed, flagged
    records red (hollow where left out of the fit)."""
    res = data.get("residuals") or []
    if not res:
        return "<p>No residuals in this result.</p>"
    w = np.array([r["whitened"] for r in res], dtype=float)
    thr = (data.get("noise") or {}).get("outlier_threshold")
    top = max(float(np.nanmax(w)) if np.isfinite(w).any() else 1.0, thr or 0.0) * 1.1 or 1.0
    pad, n = 40, len(res)
    x = lambda i: pad + (width - 2 * pad) * (i + 0.5) / n                       # noqa: E731
    y = lambda v: height - pad - (height - 2 * pad) * min(v, top) / top          # noqa: E731
    marks = []
    for i, r in enumerate(res):
        colour = _COLOURS["outlier"] if r.get("outlier") else _COLOURS["sensor"]
        fill = "none" if not r.get("used", True) else colour
        where = f" (line {r['line']})" if "line" in r else ""
        marks.append(f"<circle cx='{x(i):.1f}' cy='{y(r['whitened']):.1f}' r='3.5' fill='{fill}' stroke='{colour}'>"
                     f"<title>record {i}{where}: whitened {r['whitened']:.3g}, {r['rotation_deg']:.3g} deg, "
                     f"{r['translation_mm']:.3g} mm</title></circle>")
    line = (f"<line x1='{pad}' x2='{width - pad}' y1='{y(thr):.1f}' y2='{y(thr):.1f}' stroke='#d62728' "
            f"stroke-dasharray='5,4'/><text x='{width - pad}' y='{y(thr) - 4:.1f}' text-anchor='end' "
            f"class='axis'>outlier threshold {thr:.3g}</text>") if thr else ""
    axes = (f"<line x1='{pad}' x2='{pad}' y1='{pad}' y2='{height - pad}' stroke='#888'/>"
            f"<line x1='{pad}' x2='{width - pad}' y1='{height - pad}' y2='{height - pad}' stroke='#888'/>"
            f"<text x='{pad - 4}' y='{pad + 4}' text-anchor='end' class='axis'>{top:.3g}</text>"
            f"<text x='{pad - 4}' y='{height - pad}' text-anchor='end' class='axis'>0</text>"
            f"<text x='{width / 2}' y='{height - 8}' text-anchor='middle' class='axis'>record (0-based; "
            f"red: flagged, hollow: left out)</text>")
    return (f"<svg class='figure' id='residual-chart' width='{width}' height='{height}' "
            f"viewBox='0 0 {width} {height}'>{axes}{line}{''.join(marks)}</svg>")


def _uncertainty_bars(data: dict, width: int = 760) -> str:
    """SVG: each unknown's 3-sigma per axis of its tangent, rotation (deg) and translation (mm),
    each kind on its own scale."""
    names = [k for k in ("X", "Y", "Z") if isinstance(data.get(k), dict) and data[k].get("sigma_rot_deg")]
    if not names:
        return "<p>No covariance in this result (the linear method has no noise model).</p>"
    rows = [(k, kind, axis, 3.0 * data[k][key][j]) for k in names
            for kind, key, axis_names in (("deg", "sigma_rot_deg", "rx ry rz"), ("mm", "sigma_trans_mm", "x y z"))
            for j, axis in enumerate(axis_names.split())]
    top = {u: max(v for _, kind, _, v in rows if kind == u) or 1.0 for u in ("deg", "mm")}
    h, left, bar = 16, 110, (width - 110 - 90) / 2
    out = []
    for i, (k, unit, axis, v) in enumerate(rows):
        x0 = left + (0 if unit == "deg" else bar + 45)
        yy = 24 + (i // 6) * (3 * h + 12) + (i % 3) * h          # one line per axis, rotation | translation
        size = max(bar * v / top[unit], 1)
        out.append(f"<rect x='{x0:.1f}' y='{yy}' width='{size:.1f}' height='{h - 4}' "
                   f"fill='{_COLOURS['sensor'] if unit == 'deg' else _COLOURS['flange2']}'>"
                   f"<title>{k} {axis}: 3 sigma {v:.3g} {unit}</title></rect>"
                   f"<text x='{x0 - 4:.1f}' y='{yy + h - 6}' text-anchor='end' class='axis'>"
                   f"{k + ' ' if i % 3 == 0 else ''}{axis}</text>"
                   f"<text x='{x0 + size + 3:.1f}' y='{yy + h - 6}' class='axis'>{v:.2g}</text>")
    height = 24 + len(names) * (3 * h + 12)
    head = (f"<text x='{left}' y='14' class='axis'>3-sigma rotation (deg)</text>"
            f"<text x='{left + bar + 45:.1f}' y='14' class='axis'>3-sigma translation (mm)</text>")
    return (f"<svg class='figure' id='uncertainty-bars' width='{width}' height='{height}' "
            f"viewBox='0 0 {width} {height}'>{head}{''.join(out)}</svg>")


def worst_images(result, observations, worst: int = 3) -> dict:
    """The corners of the ``worst`` images of a calibration from images (an
    ImageCalibrationResult and its axbycz.vision.targets observations) as plain data for the
    page: image name -> {"detected", "fitted": (n, 2) px lists, "left_out": (n,) bools, "rms"}."""
    by_name = {im.name: im for im in observations.images}
    order = sorted(result.images, key=lambda n: -result.image_rms[n])[:max(worst, 0)]
    out = {}
    for name in order:
        im = by_name[name]
        out[name] = {"detected": np.asarray(im.uv).tolist(), "fitted": np.asarray(result.predicted[name]).tolist(),
                     "left_out": np.isin(im.ids, result.outlier_corners.get(name, [])).tolist(),
                     "rms": float(result.image_rms[name])}
    return out


def _image_chart(data: dict, width: int = 760, height: int = 200) -> str:
    """SVG: the reprojection RMS of every image (px), the images left out red."""
    px = data.get("pixels") or {}
    rms = px.get("image_rms_px") or {}
    if not rms:
        return ""
    names, dropped = list(rms), set(px.get("outlier_images") or [])
    top, pad = max(max(rms.values()), 1e-9) * 1.1, 40
    step = (width - 2 * pad) / len(names)
    bars = "".join(
        f"<rect x='{pad + i * step + 1:.1f}' y='{height - pad - (height - 2 * pad) * v / top:.1f}' "
        f"width='{max(step - 2, 1):.1f}' height='{(height - 2 * pad) * v / top:.1f}' "
        f"fill='{_COLOURS['outlier'] if n in dropped else _COLOURS['sensor']}'><title>{_esc(n)}: {v:.3g} px"
        f"{' (left out)' if n in dropped else ''}</title></rect>" for i, (n, v) in enumerate(rms.items()))
    axes = (f"<line x1='{pad}' x2='{width - pad}' y1='{height - pad}' y2='{height - pad}' stroke='#888'/>"
            f"<text x='{pad + 4}' y='{pad - 6}' class='axis'>RMS per image, up to {top:.3g} px</text>"
            f"<text x='{width / 2}' y='{height - 8}' text-anchor='middle' class='axis'>image (red: left out); "
            f"all corners {_num(px.get('rms_px'))} px RMS</text>")
    return (f"<svg class='figure' id='image-chart' width='{width}' height='{height}' "
            f"viewBox='0 0 {width} {height}'>{axes}{bars}</svg>")


def _corner_views(corners: dict | None, image_size=None, width: int = 360, magnify: float = 20.0) -> str:
    """SVG per worst image, the image's frame ``image_size`` (w, h px; else the corners' extent)
    ``width`` wide: detected corners (green circles), the fit's (red crosses), the residual
    drawn ``magnify`` times long, corners left out orange."""
    out = []
    for name, c in (corners or {}).items():
        det, fit = np.asarray(c["detected"], dtype=float), np.asarray(c["fitted"], dtype=float)
        lo, hi = ((np.zeros(2), np.asarray(image_size, dtype=float)) if image_size else
                  (np.minimum(det.min(0), fit.min(0)), np.maximum(det.max(0), fit.max(0))))
        s = (width - 4) / max(float(hi[0] - lo[0]), 1e-9)
        height = int(4 + s * (hi[1] - lo[1]))
        P = lambda u: 2 + s * (u - lo)                                         # noqa: E731
        marks = []
        for d, f, left in zip(det, fit, c["left_out"]):
            (x, y), (fx, fy) = P(d), P(f)
            ex, ey = P(d + magnify * (f - d))
            marks.append(f"<line x1='{x:.1f}' y1='{y:.1f}' x2='{ex:.1f}' y2='{ey:.1f}' stroke='#bbb'/>"
                         f"<circle cx='{x:.1f}' cy='{y:.1f}' r='3' fill='none' "
                         f"stroke='{'#ff7f0e' if left else '#2ca02c'}'/>"
                         f"<path d='M{fx - 3:.1f},{fy:.1f}h6M{fx:.1f},{fy - 3:.1f}v6' stroke='#d62728'/>")
        out.append(f"<figure><svg class='figure corners' width='{width}' height='{height}' "
                   f"viewBox='0 0 {width} {height}'><rect x='1' y='1' width='{width - 2}' height='{height - 2}' "
                   f"fill='none' stroke='#ccc'/>{''.join(marks)}</svg><figcaption>{_esc(name)}: "
                   f"{c['rms']:.3g} px RMS (circles detected, crosses fitted, residuals x{magnify:g})"
                   f"</figcaption></figure>")
    return "".join(out)


def _noise_table(data: dict) -> str:
    nz = data.get("noise") or {}
    comps = nz.get("components") or []
    if not comps:
        return f"<p>Noise: {_esc(nz.get('source', 'not recorded'))}.</p>"
    rows = "".join(
        f"<tr><td>{_esc(c['name'])}</td><td>{'pooled' if c.get('pooled') else ''}</td>"
        f"<td>{_num(np.degrees(c['sigma']) if c['kind'] == 'rotation' else 1e3 * c['sigma'])}"
        f" {'deg' if c['kind'] == 'rotation' else 'mm'}</td>"
        f"<td>{_num(None if c.get('sigma_se') is None else (np.degrees(c['sigma_se']) if c['kind'] == 'rotation' else 1e3 * c['sigma_se']))}"
        f"</td></tr>" for c in comps)
    adequacy = nz.get("adequacy") or {}
    test = (f"<p class='small'>Noise model adequacy: {_esc(adequacy.get('test'))}, p = {_num(adequacy.get('p_value'))}"
            "</p>") if adequacy else ""
    return (f"<p>Noise {_esc(nz.get('source', ''))} ({_esc(nz.get('model', ''))}).</p><table><tr><th>component</th>"
            f"<th></th><th>sigma</th><th>standard error</th></tr>{rows}</table>{test}")


def _estimates_table(data: dict) -> str:
    rows = []
    for k in ("X", "Y", "Z"):
        T = _pose(data, k)
        if T is None:
            continue
        t = 1e3 * T[:3, 3]
        q = data[k].get("quaternion_xyzw") or []
        rows.append(f"<tr><td>{k}</td><td>{_esc(_label(data, k, 0, ''))} &rarr; {_esc(_label(data, k, 1, ''))}</td>"
                    f"<td>{' '.join(f'{v:+.3f}' for v in t)}</td><td>{' '.join(f'{v:+.6f}' for v in q)}</td></tr>")
    return ("<table><tr><th>unknown</th><th>parent &rarr; child</th><th>translation (mm)</th>"
            f"<th>quaternion x y z w</th></tr>{''.join(rows)}</table>"
            f"<p class='small'>{_esc(data.get('covariance_convention', ''))}</p>")


_STYLE = """body{font-family:sans-serif;margin:24px;max-width:820px;color:#222}
h1{font-size:22px}h2{font-size:18px;border-bottom:1px solid #ccc;margin-top:28px}h3{font-size:15px}
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
.ok{color:#1a7f37;font-weight:bold}.check{color:#b35900;font-weight:bold}.small{font-size:12px;color:#555}
.axis{font-size:11px;fill:#444}canvas{border:1px solid #ccc;cursor:grab}
ul.warnings li{color:#b35900}figure{display:inline-block;margin:6px}figcaption{font-size:12px}"""

_SCRIPT = r"""
(function(){
var body=document.body;
window.addEventListener('error',function(e){body.dataset.errors=(body.dataset.errors||'')+e.message+';';});
var S=JSON.parse(document.getElementById('scene').textContent);
var cv=document.getElementById('view3d'),g=cv.getContext('2d');
var yaw=0.7,pitch=0.45,zoom=1,drag=null,rec=0;
var names=Object.keys(S.records),nrec=names.length?S.records[names[0]].length:0;
location.hash.slice(1).split('&').forEach(function(kv){var p=kv.split('=');var v=parseFloat(p[1]);
 if(!isNaN(v)){if(p[0]==='yaw')yaw=v;if(p[0]==='pitch')pitch=v;if(p[0]==='zoom')zoom=v;
  if(p[0]==='record')rec=Math.max(0,Math.min(nrec-1,Math.round(v)));}});
var slider=document.getElementById('record'),shown=document.getElementById('record-shown');
if(nrec){slider.max=nrec-1;slider.value=rec;}else{slider.style.display='none';}
function frames(){var F=Object.assign({},S.frames);names.forEach(function(n){F[n+' ('+rec+')']=S.records[n][rec];});
 shown.textContent=nrec?('record '+rec+' of '+nrec):'';return F;}
var all=[];Object.values(S.frames).forEach(function(T){all.push([T[0][3],T[1][3],T[2][3]]);});
names.forEach(function(n){S.records[n].forEach(function(T){all.push([T[0][3],T[1][3],T[2][3]]);});});
Object.values(S.points).forEach(function(P){P.forEach(function(p){all.push(p);});});
var c=[0,0,0];all.forEach(function(p){for(var k=0;k<3;k++)c[k]+=p[k]/all.length;});
var r=1e-3;all.forEach(function(p){r=Math.max(r,Math.hypot(p[0]-c[0],p[1]-c[1],p[2]-c[2]));});
function proj(p){var x=p[0]-c[0],y=p[1]-c[1],z=p[2]-c[2];
 var x1=Math.cos(yaw)*x-Math.sin(yaw)*y,y1=Math.sin(yaw)*x+Math.cos(yaw)*y;
 var z2=Math.cos(pitch)*z-Math.sin(pitch)*y1;var s=zoom*0.42*Math.min(cv.width,cv.height)/r;
 return [cv.width/2+s*x1,cv.height/2-s*z2];}
function draw(){g.fillStyle='#fff';g.fillRect(0,0,cv.width,cv.height);
 Object.keys(S.points).forEach(function(k){g.fillStyle=S.colours[k]||'#000';
  S.points[k].forEach(function(p){var q=proj(p);g.fillRect(q[0]-2,q[1]-2,4,4);});});
 var L=0.25*r;g.lineWidth=2;g.font='12px sans-serif';
 var F=frames();
 Object.keys(F).forEach(function(name){var T=F[name],o=[T[0][3],T[1][3],T[2][3]],q0=proj(o);
  ['#d62728','#2ca02c','#1f77b4'].forEach(function(col,j){var e=[o[0]+L*T[0][j],o[1]+L*T[1][j],o[2]+L*T[2][j]];
   var q=proj(e);g.strokeStyle=col;g.beginPath();g.moveTo(q0[0],q0[1]);g.lineTo(q[0],q[1]);g.stroke();});
  g.fillStyle='#000';g.fillText(name,q0[0]+4,q0[1]-4);});
 var y=16;g.font='11px sans-serif';Object.keys(S.points).forEach(function(k){g.fillStyle=S.colours[k]||'#000';
  g.fillRect(8,y-8,8,8);g.fillStyle='#333';g.fillText(k+' ('+S.points[k].length+')',20,y);y+=14;});}
cv.addEventListener('pointerdown',function(e){drag=[e.clientX,e.clientY];cv.setPointerCapture(e.pointerId);});
cv.addEventListener('pointerup',function(){drag=null;});
cv.addEventListener('pointermove',function(e){if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;
 pitch+=(e.clientY-drag[1])*0.01;drag=[e.clientX,e.clientY];draw();});
cv.addEventListener('wheel',function(e){e.preventDefault();zoom*=e.deltaY<0?1.1:1/1.1;draw();},{passive:false});
slider.addEventListener('input',function(){rec=parseInt(slider.value,10);draw();});
draw();
document.querySelectorAll('.figure').forEach(function(el){var b=el.getBoundingClientRect();
 el.dataset.box=JSON.stringify([b.left+window.scrollX,b.top+window.scrollY,b.width,b.height]);});
body.dataset.ready='1';
})();
"""


def html_report(data: dict, poses: dict | None = None, *, corners: dict | None = None, title: str = "") -> str:
    """The report page (one self-contained HTML document) of the result ``data`` (a result
    file's dict), with the captured ``poses`` ("A", "B", "C": (N, 4, 4), metres) in the 3D view
    where given and, for a calibration from images, the worst images' ``corners``
    (:func:`worst_images`)."""
    scene = json.dumps(scene_of(data, poses)).replace("</", "<\\/")
    name = title or f"axbycz {data.get('problem', '')} calibration"
    images = (data.get("pixels") or {}).get("image_rms_px")
    count = f"{len(images)} images" if images else f"{data.get('n_measurements', len(data.get('residuals') or []))} measurements"
    sections = [
        ("Verdict", _verdict(data)),
        ("Findings", _findings(data)),
        ("Frames and captured poses", "<canvas class='figure' id='view3d' width='760' height='480'></canvas>"
         "<p><input type='range' id='record' min='0' max='0' value='0' style='width:600px'> "
         "<span id='record-shown' class='small'></span></p>"
         "<p class='small'>Drag to rotate, wheel to zoom; the slider picks the record whose frames are drawn. "
         "Axes: x red, y green, z blue; every record's positions as points (metres, in the first frame "
         "listed).</p>"),
        ("Residuals", _residual_chart(data) if data.get("residuals") or not data.get("pixels") else
         _image_chart(data) + _corner_views(corners, (data.get("camera") or {}).get("size"))),
        ("Uncertainty of each unknown", _uncertainty_bars(data)),
        ("Estimates", _estimates_table(data)),
        ("Noise", _noise_table(data)),
    ]
    body = "".join(f"<h2 id='{t.split()[0].lower()}'>{t}</h2>{s}" for t, s in sections)
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>{_esc(name)}</title><style>{_STYLE}</style></head><body>"
            f"<h1>{_esc(name)}</h1><p class='small'>{count}; input {_esc(data.get('input', ''))}; "
            f"axbycz {_esc(data.get('version', ''))}</p>{body}"
            f"<script type='application/json' id='scene'>{scene}</script><script>{_SCRIPT}</script>"
            "</body></html>\n")
