"""The navigation report: one self-contained HTML file for a navigation result.

Input: the JSON that ``xnav navigate CONFIG -o R.json`` (the paper's recipe,
``xnav_result = "sepo"``), ``xnav navigate CONFIG --joint -o R.json`` (``"joint"``) or
``xnav demo`` (``"demo"``: both, with the Cramer-Rao bound and the truth) writes, and
optionally the ``truth.json`` of ``xnav simulate``. Output, in this order:

1. the answer: position and velocity at t0 with their 1 and 3 sigma, the principal axes
   of the position covariance and the weak axis (the largest, with its angle to the
   pulsar), against the truth where known (error, error / sigma, chi2 of the 6-d error);
2. the pulse profile folded with the prior orbit and with each solution;
3. the recipe's element scans with their Gaussian fits (the paper's Fig. 3);
4. the position error ellipses at t0 (recipe as quoted, joint, bound, truth, prior) in
   the radial / along-track / cross-track frame;
5. the fit's stages (the recipe's passes and scans; the joint fit's stages);
6. provenance: the command lines, the xnav version, the inputs' sha256, the settings.

Self-contained: the figures are inline PNG (base64 data URIs), the style sheet is
inline, nothing is fetched. One small inline script records, when the page has
loaded, whether every figure decoded, where each lies on the page, and any script or
loading error, into attributes of ``<body>`` and of each figure and into the page's last
line (the browser test reads them; the report reads the same without it). Written by hand with the standard library's ``html``
escaping: a template engine would be a dependency for one page of fixed layout.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from xnav.errors import XnavError
from xnav.orbit.elements import element_difference

ELEMENTS = ("a", "e", "i", "raan", "argp", "M")
#: display unit and factor from SI (the recipe's JSON uses these units already)
DISPLAY = {"a": ("m", 1.0), "e": ("", 1.0), "i": ("deg", 180 / math.pi),
           "raan": ("deg", 180 / math.pi), "argp": ("deg", 180 / math.pi),
           "M": ("deg", 180 / math.pi)}
STATE = ("x", "y", "z", "vx", "vy", "vz")
#: the truth's epoch and the result's t0 must agree to this (s): the report compares
#: states at one instant, and 1 ms is 8 m along track, below any quoted sigma here
EPOCH_TOL_S = 1e-3


# ---------------------------------------------------------------------- the model
@dataclass
class Solution:
    key: str                 # recipe, joint, bound, prior
    label: str
    state: np.ndarray | None  # r (m), v (m/s) at t0, GCRS
    cov: np.ndarray | None    # 6x6 (m, m/s); None: no covariance
    elements: np.ndarray | None = None  # SI
    sigma: np.ndarray | None = None      # SI, 1 sigma
    notes: list = field(default_factory=list)
    likelihood_ratio: float | None = None   # 2 [L(estimate) - L(truth)], where computed

    @property
    def cov_finite(self) -> bool:
        return self.cov is not None and bool(np.all(np.isfinite(self.cov)))


def _arr(x, shape=None):
    if x is None:
        return None
    a = np.array([[np.nan if v is None else v for v in row] for row in x] if shape == 2
                 else [np.nan if v is None else v for v in x], dtype=float)
    return a


def _from_display(d: dict) -> np.ndarray:
    return np.array([np.nan if d.get(n) is None else d[n] / DISPLAY[n][1] for n in ELEMENTS])


def _state_of(elements) -> np.ndarray | None:
    from xnav.orbit.elements import Elements, elements_to_state

    el = np.asarray(elements, float)
    if not np.all(np.isfinite(el)):
        return None
    try:
        r, v = elements_to_state(Elements.from_array(el))
    except ValueError:
        return None
    return np.concatenate([r, v])


def recipe_solution(r: dict) -> Solution:
    st = r["state_t0"]
    cov = _arr(st.get("covariance"), 2)
    s = Solution("recipe", "recipe (as quoted)", _arr(st["r_m"] + st["v_m_s"]), cov,
                 _from_display(r["estimate"]), _from_display(r["sigma"]))
    bad = [n for n in ELEMENTS if r["sigma"].get(n) is None]
    if bad:
        s.notes.append("the Gaussian fit of " + ", ".join(bad) + " failed: their errors are "
                       "unknown, and so is every state error they feed")
    s.notes.append("state covariance from the element sigmas through the elements -> state "
                   "Jacobian, the elements taken as independent (as the paper does)")
    return s


def joint_solution(j: dict) -> Solution:
    st = j["state_t0"]
    el = np.array([j["elements"][n] for n in ELEMENTS], float)
    sg = np.array([np.nan if j["element_sigma"][n] is None else j["element_sigma"][n]
                   for n in ELEMENTS], float)
    s = Solution("joint", "joint", _arr(st["r_m"] + st["v_m_s"]), _arr(st["covariance"], 2),
                 el, sg)
    if not j.get("success", False):
        s.notes.append(f"the joint fit did not converge: {j.get('message', '')}")
    if j.get("likelihood_ratio") is not None:
        s.likelihood_ratio = float(j["likelihood_ratio"])
        s.notes.append("likelihood ratio 2 [L(estimate) - L(truth)]: the test of the truth "
                       "that needs no linearisation (the Gaussian ellipsoid at the estimate "
                       "can be too thin where the log-likelihood is not quadratic over the error)")
    return s


@dataclass
class Report:
    kind: str
    epoch: dict
    solutions: list
    truth: np.ndarray | None = None           # state at t0
    truth_elements: np.ndarray | None = None  # SI
    truth_source: str = ""
    prior_elements: np.ndarray | None = None
    pulsar: tuple | None = None               # (name, unit direction)
    recipe: dict | None = None
    joint: dict | None = None
    demo: dict | None = None

    def get(self, key):
        return next((s for s in self.solutions if s.key == key), None)


def model(result: dict, truth_json: dict | None = None, source: str = "RESULT.json") -> Report:
    """The report's view of ``result`` (and of the simulator's ``truth_json``)."""
    kind = result.get("xnav_result") if isinstance(result, dict) else None
    try:
        if kind == "sepo":
            rec, joint, demo = result, None, None
        elif kind == "joint":
            rec, joint, demo = None, result, None
        elif kind == "demo":
            rec, joint, demo = result["sepo"], result.get("joint"), result
        else:
            raise XnavError(f"{source}: field 'xnav_result' is {kind!r}, not a result of "
                            "xnav navigate (-o), xnav navigate --joint (-o) or xnav demo")
        epoch = (rec or joint)["epoch_t0"]
        sols = []
        if rec is not None:
            sols.append(recipe_solution(rec))
        if joint is not None and "state_t0" in joint:
            sols.append(joint_solution(joint))
        rep = Report(kind, epoch, sols, recipe=rec, joint=joint, demo=demo)
        if rec is not None:
            rep.prior_elements = _from_display(rec["prior"])
        elif joint is not None:
            rep.prior_elements = np.asarray(joint["prior_elements"], float)
        pd = (rec or joint or {}).get("pulsar_direction")
        if pd:
            rep.pulsar = (pd["name"], np.asarray(pd["icrs"], float))
        if demo is not None and demo.get("bound", {}).get("state_covariance") is not None:
            b = demo["bound"]
            rep.solutions.append(Solution("bound", b.get("label", "Cramer-Rao bound"), None,
                                          _arr(b["state_covariance"], 2),
                                          sigma=_arr(b.get("element_sigma"))))
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        if isinstance(exc, XnavError):
            raise
        raise XnavError(f"{source}: missing or malformed field {exc}: not a complete xnav "
                        "result; write it again with the current xnav") from None
    # the truth: --truth first, else what the result holds
    if truth_json is not None:
        rep.truth_elements, rep.truth_source = _truth_from_simulate(truth_json, epoch)
    elif demo is not None and demo.get("truth", {}).get("elements") is not None:
        rep.truth_elements = np.asarray(demo["truth"]["elements"], float)
        rep.truth_source = demo["truth"].get("source", "the demo's simulation")
    elif rec is not None and rec.get("truth"):
        rep.truth_elements = _from_display(rec["truth"])
        rep.truth_source = "the result's 'truth' field"
    if rep.truth_elements is not None:
        rep.truth = _state_of(rep.truth_elements)
    bound = rep.get("bound")
    if bound is not None:
        bound.state = rep.truth
    if rep.prior_elements is not None:
        rep.solutions.insert(0, Solution("prior", "prior", _state_of(rep.prior_elements), None,
                                         rep.prior_elements))
    return rep


def _truth_from_simulate(t: dict, epoch: dict, source: str = "TRUTH.json"):
    if not isinstance(t, dict) or "true_elements" not in t:
        raise XnavError(f"{source}: no field 'true_elements': give the truth.json that "
                        "xnav simulate writes")
    te = t["true_elements"]
    try:
        el = np.array([te["a_m"], te["e"], te["i_rad"], te["raan_rad"], te["argp_rad"],
                       te["M_rad"]], float)
        dt = ((int(t["mjdref"]) - int(epoch["mjdref"])) * 86400.0 + float(te["epoch_tt_s"])
              - float(epoch["t_tt_s"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise XnavError(f"{source}: field 'true_elements' lacks or garbles {exc}: give the "
                        "truth.json that xnav simulate writes") from None
    if not abs(dt) <= EPOCH_TOL_S:
        raise XnavError(f"{source}: the true elements' epoch {te.get('epoch_utc', '?')} is "
                        f"{dt:.6g} s from the result's t0 {epoch.get('utc')}: navigate with "
                        "the prior at the simulation's epoch")
    return el, f"{source} (xnav simulate)"


# ---------------------------------------------------------------------- numbers
def _p(c: float, dof: int) -> float:
    from scipy.stats import chi2 as chi2_dist

    return float(chi2_dist.sf(c, dof))


def chi2_of(err, cov):
    """(chi2, dof, p) of a 6-d error under a covariance; None if not computable (not
    finite, or not positive definite to the eigenvalues' rounding)."""
    if err is None or cov is None or not np.all(np.isfinite(cov)) or not np.all(np.isfinite(err)):
        return None
    sd = np.sqrt(np.diag(cov))
    if not np.all(sd > 0):
        return None
    corr = cov / np.outer(sd, sd)       # unit-free: m and m/s mixed in one matrix
    w, v = np.linalg.eigh(0.5 * (corr + corr.T))
    if not w.min() > 1e-12:
        return None
    c = float(np.sum((v.T @ (err / sd)) ** 2 / w))
    return c, err.size, _p(c, err.size)


def element_chi2(err_el, sigma_el):
    """(chi2, dof, p) of the element errors under independent sigmas: what the recipe
    quotes (its state covariance is that one pushed through the elements -> state
    Jacobian; near e = 0 argp and M are nearly one angle, which makes the state
    covariance singular to rounding, so the test is done where the errors were made)."""
    if err_el is None or sigma_el is None:
        return None
    e, s = np.asarray(err_el, float), np.asarray(sigma_el, float)
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(s)) and np.all(s > 0)):
        return None
    c = float(np.sum((e / s) ** 2))
    return c, e.size, _p(c, e.size)


def axes_of(cov3, error3=None, direction=None) -> list | None:
    from xnav.fisher import principal_axes

    if cov3 is None or not np.all(np.isfinite(cov3)):
        return None
    ax, vec = principal_axes(cov3)
    out = []
    for k, s in enumerate(ax):
        w = vec[:, k]
        row = {"sigma": float(s), "direction": w}
        if direction is not None:
            row["angle_deg"] = math.degrees(math.acos(min(1.0, abs(float(w @ direction)))))
        if error3 is not None:
            row["error"] = float(error3 @ w)
        out.append(row)
    return out


def rtn_basis(state) -> np.ndarray:
    r, v = np.asarray(state[:3], float), np.asarray(state[3:], float)
    R = r / np.linalg.norm(r)
    N = np.cross(r, v)
    N /= np.linalg.norm(N)
    return np.vstack([R, np.cross(N, R), N])


def frame_chi2(rep: Report):
    """(chi2, 6, p) of the truth in the joint estimate's orbit-frame covariance, or None."""
    fr = (rep.joint or {}).get("orbit_frame")
    if not fr or rep.truth is None:
        return None
    from xnav.orbit.orientation import OrbitFrameChart

    chart = OrbitFrameChart.from_frame(fr["reference_frame"])
    try:
        d = np.asarray(fr["theta"][:6], float) - chart.from_state(rep.truth)
        c = float(d @ np.linalg.solve(np.asarray(fr["covariance"], float)[:6, :6], d))
    except (ValueError, np.linalg.LinAlgError, XnavError):
        return None
    return (c, 6, _p(c, 6))


def summary(rep: Report) -> list[dict]:
    """One row per solution: the numbers the answer table, the demo's screen and the
    verdict use (SI)."""
    d = rep.pulsar[1] if rep.pulsar else None
    rows = []
    for s in rep.solutions:
        row = {"key": s.key, "label": s.label, "solution": s}
        err = None if (s.state is None or rep.truth is None or s.key == "bound") else s.state - rep.truth
        row["error"] = err
        if err is not None:
            row["dr_m"] = float(np.linalg.norm(err[:3]))
            row["dv_m_s"] = float(np.linalg.norm(err[3:]))
        if s.cov is not None:
            sd = np.sqrt(np.abs(np.diag(s.cov)))
            row["sigma_state"] = sd
            row["axes"] = axes_of(s.cov[:3, :3], None if err is None else err[:3], d)
            row["vaxes"] = axes_of(s.cov[3:, 3:], None if err is None else err[3:])
            if s.key == "recipe":
                row["chi2"] = element_chi2(
                    None if rep.truth_elements is None
                    else element_difference(s.elements, rep.truth_elements), s.sigma)
                row["chi2_how"] = "elements, independent (as quoted)"
            else:
                row["chi2"] = chi2_of(err, s.cov)
                row["chi2_how"] = "state, linearised at the estimate"
                fc = frame_chi2(rep) if s.key == "joint" else None
                if fc is not None:       # the form the joint estimate quotes
                    row["chi2_state"] = row["chi2"]
                    row["chi2"] = fc
                    row["chi2_how"] = "orbit frame (as quoted)"
            lr = s.likelihood_ratio
            if lr is not None and err is not None:
                row["lr"] = (lr, 6, _p(lr, 6))
            if err is not None:
                with np.errstate(invalid="ignore", divide="ignore"):
                    z = np.abs(err) / sd
                row["inside_3sigma"] = bool(np.all(z <= 3)) if np.all(np.isfinite(z)) else None
        rows.append(row)
    return rows


def verdict(rep: Report, rows=None) -> str:
    """One sentence: does each estimate hold the truth inside its quoted errors?"""
    rows = summary(rep) if rows is None else rows
    if rep.truth is None:
        j = next((r for r in rows if r["key"] in ("joint", "recipe") and r.get("axes")), None)
        if j is None:
            return "verdict: no truth and no finite covariance: nothing to judge"
        w = j["axes"][0]
        return (f"verdict: no truth given; the {j['label']} position is known to "
                f"{3 * w['sigma'] / 1e3:.3g} km (3 sigma) along its weak axis")
    parts = []
    for r in rows:
        if r["key"] not in ("recipe", "joint"):
            continue
        c = r.get("lr") or r.get("chi2")
        if c is None:
            parts.append(f"{r['label']}: {r['dr_m'] / 1e3:.3g} km off, its errors unknown")
            continue
        what = "likelihood ratio" if r.get("lr") else "chi2"
        ok = c[2] > 1e-3
        parts.append(f"{r['label']}: {r['dr_m'] / 1e3:.3g} km off, the truth "
                     f"{'inside' if ok else 'OUTSIDE'} its quoted errors ({what} {c[0]:.3g} "
                     f"for {c[1]} dof, p = {c[2]:.2g})")
    return "verdict: " + ("; ".join(parts) if parts else "no estimate")


# ---------------------------------------------------------------------- HTML helpers
def esc(x) -> str:
    return html.escape(str(x), quote=True)


def num(x, fmt=".6g", unit="") -> str:
    """A number cell's text; '-' for unknown (None, NaN, inf: infinite)."""
    if x is None:
        return "-"
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "infinite"
    return format(x, fmt) + (f" {unit}" if unit else "")


def td(x, fmt=".6g", key=None) -> str:
    """A numeric cell; ``data-v`` holds the full-precision value (the browser test
    compares it and the text with the JSON)."""
    v = "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else repr(float(x))
    k = f' data-k="{esc(key)}"' if key else ""
    return f'<td class="n"{k} data-v="{v}">{esc(num(x, fmt))}</td>'


def table(head, rows, tid=None, caption=None) -> str:
    i = f' id="{esc(tid)}"' if tid else ""
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    h = "".join(f"<th>{esc(c)}</th>" for c in head)
    thead = f"<thead><tr>{h}</tr></thead>" if any(head) else ""
    body = "".join("<tr>" + "".join(r) + "</tr>" for r in rows)
    return f"<table{i}>{cap}{thead}<tbody>{body}</tbody></table>"


def th(x) -> str:
    return f"<th scope=\"row\">{esc(x)}</th>"


def img(png: bytes, alt: str, fid: str) -> str:
    b64 = base64.b64encode(png).decode("ascii")
    return (f'<figure><img id="{esc(fid)}" class="fig" alt="{esc(alt)}" '
            f'src="data:image/png;base64,{b64}"><figcaption>{esc(alt)}</figcaption></figure>')


STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;
 margin:0 auto;max-width:1180px;padding:1em 2em;color:#1a1a1a;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em} h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
h3{font-size:1.02em;margin-bottom:.3em}
table{border-collapse:collapse;margin:.4em 0 1em 0;font-size:.88em}
caption{text-align:left;font-weight:600;padding:.2em 0}
th,td{border:1px solid #d0d0d0;padding:.18em .5em} thead th{background:#f2f2f2}
td.n{text-align:right;font-variant-numeric:tabular-nums;font-family:ui-monospace,Menlo,Consolas,monospace}
th[scope=row]{text-align:left;font-weight:500;background:#fafafa}
.answer{background:#f6f9ff;border:1px solid #c5d5f0;padding:.6em 1em;border-radius:4px}
.verdict{font-weight:600} .note{color:#555;font-size:.88em} .bad{color:#b00020;font-weight:600}
figure{margin:.5em 0} img.fig{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.85em;color:#555} pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.8em}
code{font-size:.9em} .sw{display:inline-block;width:.8em;height:.8em;margin-right:.3em;vertical-align:middle}
"""

CHECK_SCRIPT = """
(function(){var errs=[];
window.addEventListener('error',function(e){var t=e.target;
 errs.push(t&&t.tagName?('failed to load '+t.tagName+' '+(t.id||'')):String(e.message));},true);
window.addEventListener('load',function(){var im=document.images,ok=0;
 for(var i=0;i<im.length;i++){im[i].setAttribute('data-natural-width',im[i].naturalWidth);
  var r=im[i].getBoundingClientRect();
  im[i].setAttribute('data-box',[r.left+window.scrollX,r.top+window.scrollY,r.width,r.height].join(','));
  if(im[i].complete&&im[i].naturalWidth>0)ok++;}
 var b=document.body;b.setAttribute('data-figures',im.length);b.setAttribute('data-figures-ok',ok);
 b.setAttribute('data-errors',JSON.stringify(errs));
 var c=document.getElementById('page-check');
 if(c)c.textContent='page check: '+ok+' of '+im.length+' figures decoded; '+
  (errs.length?errs.length+' error(s): '+errs.join('; '):'no script errors');});})();
"""


# ---------------------------------------------------------------------- sections
def _km(x, fmt=".4g"):
    return num(None if x is None else x / 1e3, fmt)


def _answer(rep: Report, rows) -> str:
    ep = rep.epoch
    name = rep.pulsar[0] if rep.pulsar else "the pulsar"
    main = next((r for r in rows if r["key"] == "joint"), None) or \
        next((r for r in rows if r["key"] == "recipe"), None)
    out = ["<h2 id=\"answer\">The answer: the state at t0</h2>", '<div class="answer">']
    out.append(f"<p>t0 = <b>{esc(ep['utc'])} UTC</b> (MJD {ep['mjd_tt']:.8f} TT), GCRS. "
               + (f"Truth: {esc(rep.truth_source)}." if rep.truth is not None else
                  "No truth given (<code>--truth TRUTH.json</code> compares with one).") + "</p>")
    if main is not None:
        s = main["solution"]
        r = s.state
        parts = [f"<b>{esc(s.label)}</b>: r = ({', '.join(_km(x, '.6f') for x in r[:3])}) km, "
                 f"v = ({', '.join(num(x, '.4f') for x in r[3:])}) m/s"]
        if main.get("axes"):
            w = main["axes"][0]
            ang = f", {w['angle_deg']:.1f} deg to {esc(name)}" if "angle_deg" in w else ""
            parts.append(f"weak axis {_km(3 * w['sigma'], '.3g')} km (3 sigma){ang}; the "
                         "others " + ", ".join(f"{_km(3 * a['sigma'], '.3g')} km" for a in main["axes"][1:]))
        if "dr_m" in main:
            parts.append(f"error vs truth |dr| = {_km(main['dr_m'], '.4g')} km, "
                         f"|dv| = {num(main['dv_m_s'], '.4g')} m/s")
        out.append("<p>" + "; ".join(parts) + ".</p>")
    out.append(f'<p class="verdict" id="verdict">{esc(verdict(rep, rows))}</p></div>')
    # the summary table: one row per solution
    head = ["", "|dr| vs truth (km)", "|dv| vs truth (m/s)", "3σ x (km)", "3σ y (km)",
            "3σ z (km)", "3σ vx (m/s)", "3σ vy (m/s)", "3σ vz (m/s)", "weak axis 3σ (km)",
            f"weak axis to {name} (deg)", "χ² of the error (6 dof)", "p", "χ² taken in",
            "2ΔlnL vs truth (6 dof)", "p (ΔlnL)"]
    body = []
    for r in rows:
        k = r["key"]
        sd = r.get("sigma_state")
        w = r["axes"][0] if r.get("axes") else None
        c = r.get("chi2")
        body.append([th(r["label"]), td(r.get("dr_m", None) and r["dr_m"] / 1e3, ".4g", f"{k}.dr_km"),
                     td(r.get("dv_m_s"), ".4g", f"{k}.dv_m_s")]
                    + [td(None if sd is None else 3 * sd[i] / 1e3, ".4g", f"{k}.sigma3_km.{i}")
                       for i in range(3)]
                    + [td(None if sd is None else 3 * sd[i], ".4g", f"{k}.sigma3_m_s.{i - 3}")
                       for i in range(3, 6)]
                    + [td(None if w is None else 3 * w["sigma"] / 1e3, ".4g", f"{k}.weak_km"),
                       td(None if w is None else w.get("angle_deg"), ".1f", f"{k}.weak_deg"),
                       td(None if c is None else c[0], ".4g", f"{k}.chi2"),
                       td(None if c is None else c[2], ".2g", f"{k}.p"),
                       f"<td>{esc(r.get('chi2_how', '') if c is not None else '')}</td>",
                       td(r["lr"][0] if r.get("lr") else None, ".4g", f"{k}.lr"),
                       td(r["lr"][2] if r.get("lr") else None, ".2g", f"{k}.lr_p")])
    out.append(table(head, body, "summary", "Each solution at t0: its error against the truth "
                     "and its quoted 3-sigma per axis and along the weak axis (prior: the "
                     "starting orbit; bound: Cramer-Rao, at the truth)"))
    # per solution: the state and the principal axes
    for r in rows:
        s = r["solution"]
        if s.key not in ("recipe", "joint"):
            continue
        sd, err = r.get("sigma_state"), r.get("error")
        body = []
        for i, n in enumerate(STATE):
            f, u = (1e-3, "km") if i < 3 else (1.0, "m/s")
            e = None if err is None else err[i] * f
            body.append([th(f"{n} ({u})"), td(s.state[i] * f, ".9g" if i < 3 else ".7g", f"{s.key}.state.{i}"),
                         td(None if sd is None else sd[i] * f, ".4g", f"{s.key}.sigma.{i}"),
                         td(None if sd is None else 3 * sd[i] * f, ".4g", f"{s.key}.sigma3.{i}"),
                         td(None if rep.truth is None else rep.truth[i] * f, ".9g" if i < 3 else ".7g"),
                         td(e, ".4g", f"{s.key}.error.{i}"),
                         td(None if (err is None or sd is None or not sd[i] > 0) else err[i] / sd[i], ".2f")])
        out.append(f"<h3>{esc(s.label)}</h3>")
        out.append(table(["", "estimate", "1σ", "3σ", "truth", "error", "error / σ"], body,
                         f"state-{s.key}"))
        for ax_key, unit, f, what in (("axes", "km", 1e-3, "position"), ("vaxes", "m/s", 1.0, "velocity")):
            axes = r.get(ax_key)
            if not axes:
                out.append(f'<p class="note">{what}: the covariance is not finite: no principal axes</p>')
                continue
            body = []
            for k, a in enumerate(axes):
                body.append([th(f"{what} axis {k + 1}" + (" (weak)" if k == 0 and what == "position" else "")),
                             td(a["sigma"] * f, ".4g", f"{s.key}.{ax_key}.{k}"),
                             td(3 * a["sigma"] * f, ".4g"),
                             f'<td class="n">{esc(", ".join(f"{c:+.3f}" for c in a["direction"]))}</td>',
                             td(a.get("angle_deg"), ".1f"),
                             td(None if "error" not in a else a["error"] * f, ".4g"),
                             td(None if "error" not in a or not a["sigma"] > 0 else a["error"] / a["sigma"], ".2f")])
            out.append(table([f"{what} ({unit})", "1σ", "3σ", "direction (GCRS x, y, z)",
                              f"angle to {name} (deg)", "error along it", "error / σ"], body,
                             f"{ax_key}-{s.key}"))
        for n in s.notes:
            out.append(f'<p class="note">{esc(n)}</p>')
    out.append(_elements_table(rep))
    return "\n".join(out)


def _orbit_frame(rep: Report) -> str:
    """The joint estimate's covariance in orbit-frame coordinates (the quoted form: the
    weak axis, a rotation of the orbit, stays Gaussian there), with the truth's chi-square
    in it when a truth is given."""
    j = rep.joint
    fr = (j or {}).get("orbit_frame")
    if not fr:
        return ""
    C = np.asarray(fr["covariance"], float)
    name = rep.pulsar[0] if rep.pulsar else "the pulsar"
    body = []
    for k, a in enumerate(fr["rotation_axes"]):
        ang = next(iter(a.get("angle_to_pulsar_deg", {}).values()), None)
        body.append([th(f"rotation {k + 1}" + (" (weak)" if k == 0 else "")),
                     td(a["sigma_rad"] * 1e6, ".4g", f"frame.rot.{k}"),
                     td(a["sigma_m_at_radius"] / 1e3, ".4g", f"frame.rot_km.{k}"),
                     td(3 * a["sigma_m_at_radius"] / 1e3, ".4g"),
                     f'<td class="n">{esc(", ".join(f"{c:+.3f}" for c in a["axis"]))}</td>',
                     td(ang, ".1f")])
    out = ['<h2 id="orbit-frame">The quoted uncertainty: orbit-frame coordinates</h2>',
           '<p class="note">The joint fit moves, and quotes, the orbit as a rotation of a '
           "reference orbit frame (rotation vector, rad) plus its semi-major axis and "
           "eccentricity vector: a rotation of the whole orbit about the line of sight is the "
           "one-pulsar weak axis, a straight line in these coordinates and a curve in the "
           "Cartesian state, whose linear 6-d ellipsoid therefore under-covers (docs/benchmarks.md "
           "measures both over Monte-Carlo seeds).</p>",
           table(["", "1σ (µrad)", "1σ at the orbit radius (km)", "3σ (km)",
                  "axis (GCRS x, y, z)", f"angle to {name} (deg)"], body, "orbit-frame-rotations"),
           table(["", "1σ", "3σ"],
                 [[th("a (m)"), td(C[3, 3] ** 0.5, ".4g", "frame.a"), td(3 * C[3, 3] ** 0.5, ".4g")],
                  [th("e_x"), td(C[4, 4] ** 0.5, ".3g", "frame.ex"), td(3 * C[4, 4] ** 0.5, ".3g")],
                  [th("e_y"), td(C[5, 5] ** 0.5, ".3g", "frame.ey"), td(3 * C[5, 5] ** 0.5, ".3g")]],
                 "orbit-frame-shape")]
    fc = frame_chi2(rep)
    if fc is not None:
        out.append(f'<p id="frame-chi2">The truth in this covariance: χ² = {fc[0]:.3g} (6 dof, '
                   f"p = {fc[2]:.2g}).</p>")
    return "\n".join(out)


def _elements_table(rep: Report) -> str:
    cols = [s for s in rep.solutions if s.elements is not None or s.sigma is not None]
    head = ["element", "unit"]
    for s in cols:
        head += [s.label] if s.key == "prior" else (
            [f"{s.label} 3σ"] if s.elements is None else [s.label, f"{s.label} 3σ"])
        if rep.truth_elements is not None and s.elements is not None and s.key != "prior":
            head.append(f"{s.label} − truth")
    if rep.truth_elements is not None:
        head.append("truth")
    body = []
    for k, n in enumerate(ELEMENTS):
        unit, f = DISPLAY[n]
        row = [th(n), f"<td>{esc(unit or '1')}</td>"]
        for s in cols:
            if s.elements is not None:
                row.append(td(s.elements[k] * f, ".10g", f"{s.key}.el.{n}"))
            if s.key != "prior":
                row.append(td(None if s.sigma is None else 3 * s.sigma[k] * f, ".4g", f"{s.key}.el3.{n}"))
            if rep.truth_elements is not None and s.elements is not None and s.key != "prior":
                row.append(td(element_difference(s.elements, rep.truth_elements)[k] * f, ".4g",
                              f"{s.key}.elerr.{n}"))
        if rep.truth_elements is not None:
            row.append(td(rep.truth_elements[k] * f, ".10g"))
        body.append(row)
    return table(head, body, "elements", "Osculating Keplerian elements at t0 (the paper's "
                 "Table 4 quantities)")


def _profiles(rep: Report) -> str:
    from xnav.report.figures import profile_png

    out = ['<h2 id="profile">The pulse profile</h2>']
    profs = {}
    for label, res in (("recipe", rep.recipe), ("joint", rep.joint)):
        p = (res or {}).get("profiles")
        if not p:
            continue
        for inst, curves in p["instruments"].items():
            d = profs.setdefault(inst, {})
            for orbit, counts in curves.items():
                name = orbit if orbit.startswith("prior") else (
                    f"{label} solution" if rep.kind == "demo" else f"{orbit} ({label})")
                d.setdefault(name, counts)
    if not profs:
        out.append('<p class="note">The result holds no profile (written by an xnav before '
                   'the report existed): navigate again to have one.</p>')
        return "\n".join(out)
    n = (rep.recipe or rep.joint)["profiles"]["n_bins"]
    out.append(img(profile_png(profs), f"Events folded with the prior orbit and with each "
                   f"solution, {n} bins, two cycles; chi2 against a flat profile in the legend "
                   "(a better orbit folds a sharper profile)", "fig-profile"))
    return "\n".join(out)


def _scans(rep: Report) -> str:
    from xnav.report.figures import scans_png

    r = rep.recipe
    out = ['<h2 id="scans">The element scans (the paper\'s Fig. 3)</h2>']
    if r is None:
        out.append('<p class="note">A joint result has no scans: it fits the six elements at '
                   'once (its stages are below).</p>')
        return "\n".join(out)
    last = r["passes"][-1]
    truth = None
    if rep.truth_elements is not None:
        truth = {n: rep.truth_elements[k] * DISPLAY[n][1] for k, n in enumerate(ELEMENTS)}
    insts = list(last["scans"])
    for k, inst in enumerate(["combined"] + [i for i in insts if i != "combined"]):
        if inst not in last["scans"] or (inst != "combined" and len(insts) <= 2):
            continue
        out.append(img(scans_png(last["scans"][inst], r["prior"], truth,
                                 f"scans of the last pass ({inst}): significance against each "
                                 "element, the other five held"),
                       f"Significance of the profile folded at each grid point of one element "
                       f"(squares) and the fitted Gaussian (line) whose centre is the estimate; "
                       f"pass {len(r['passes'])}, {inst}", f"fig-scans-{inst}"))
    return "\n".join(out)


def _ellipses(rep: Report, rows) -> str:
    from xnav.report.figures import ellipses_png

    out = ['<h2 id="ellipses">Position error ellipses at t0</h2>']
    ref = rep.truth
    if ref is None:
        ref = next((s.state for s in rep.solutions if s.key in ("joint", "recipe")), None)
    items, left = [], []
    for s in rep.solutions:
        if s.key == "prior":
            if s.state is not None:
                items.append({"key": "prior", "label": "prior", "offset_m": s.state[:3] - ref[:3]})
            continue
        state = s.state if s.state is not None else ref
        if s.cov_finite:
            items.append({"key": s.key, "label": f"{s.label}, 3σ", "offset_m": state[:3] - ref[:3],
                          "cov_m2": s.cov[:3, :3]})
        else:
            left.append(s.label)
            if s.state is not None:
                items.append({"key": s.key, "label": f"{s.label} (no finite covariance)",
                              "offset_m": state[:3] - ref[:3]})
    if rep.truth is not None:
        items.append({"key": "truth", "label": "truth", "offset_m": np.zeros(3)})
    centre = "the truth" if rep.truth is not None else "the estimate"
    out.append(img(ellipses_png(items, rtn_basis(ref), pulsar=rep.pulsar),
                   f"3-sigma ellipses (2-d marginals) of each solution's position covariance, "
                   f"centred on the solution, in the radial (R), along-track (T) and cross-track "
                   f"(N) axes of {centre}'s orbit at t0, km from {centre}", "fig-ellipses"))
    if left:
        out.append(f'<p class="note">No ellipse for {esc(", ".join(left))}: the covariance is '
                   "not finite (a failed fit leaves an element's error unknown).</p>")
    return "\n".join(out)


def _stages(rep: Report) -> str:
    out = ['<h2 id="stages">The fit\'s stages</h2>']
    r = rep.recipe
    if r is not None:
        out.append("<h3>The recipe: Gauss-Seidel passes over the six one-element scans</h3>")
        out.append(f'<p>{esc(r.get("message", ""))}; converged: {esc(r.get("converged"))}.</p>')
        body = []
        for k, p in enumerate(r["passes"]):
            row = [th(f"pass {k + 1}")]
            row += [td(p["centre"][n], ".10g") for n in ELEMENTS]
            row.append(f'<td class="n">{esc(", ".join(num(m, ".3g") for m in p["moves_sigma"]))}</td>')
            body.append(row)
        out.append(table(["", *[f"centre {n} ({DISPLAY[n][0] or '1'})" for n in ELEMENTS],
                          "moves (σ)"], body, "passes"))
        all_scans = r["passes"][-1]["scans"]
        for inst, scans in all_scans.items():
            if inst != "combined" and len(all_scans) <= 2:
                continue        # one event list: its scans are the combined ones
            body = []
            for s in scans:
                f = s["fit"]
                body.append([th(s["element"]), f"<td>{esc(s['unit'])}</td>",
                             td(len(s["deviations"]), ".0f"),
                             td(s["optimum_deviation"], ".5g", f"scan.{inst}.{s['element']}.opt"),
                             td(f.get("fwhm"), ".4g"), td(s.get("snr"), ".4g"),
                             td(s.get("snr_filtered"), ".4g"),
                             td(s.get("sigma"), ".4g", f"scan.{inst}.{s['element']}.sigma"),
                             td(s.get("sigma3"), ".4g"), td(s.get("bootstrap_sigma"), ".4g"),
                             f"<td>{'ok' if f.get('ok') else esc('failed: ' + str(f.get('message', '')))}</td>"])
            out.append(table(["element", "unit", "points", "optimum (from centre)", "FWHM",
                              "SNR", "SNR filtered", "σ = FWHM / 2 SNR", "3σ", "bootstrap σ",
                              "Gaussian fit"], body, f"scans-{inst}",
                             f"Last pass, {inst}: the Gaussian fits"))
        eng = r.get("engine")
        if eng:
            out.append("<p class=\"note\">engine: " + esc(json.dumps(eng)) + "</p>")
    j = rep.joint
    if j is not None:
        out.append("<h3>The joint fit: Levenberg-Marquardt on all six elements</h3>")
        out.append(f"<p>{esc(j.get('message', ''))} (status {esc(j.get('status'))}, "
                   f"success {esc(j.get('success'))}); {esc(j.get('nit'))} iterations, "
                   f"{esc(j.get('nfev'))} evaluations; statistic {esc(j.get('statistic_kind', j.get('statistic')))}; "
                   f"sandwich factor κ {esc(', '.join(f'{k} {v:.3f}' for k, v in (j.get('kappa') or {}).items()))}; "
                   f"prior: {esc((j.get('prior') or {}).get('source', '-'))}.</p>")
        body = []
        for k, s in enumerate(j.get("stages") or []):
            hs = s.get("half_span_s")
            body.append([th(f"stage {k + 1}"),
                         f"<td>{'all photons' if hs is None else esc(f'±{hs / 3600:.3g} h about t0')}</td>",
                         td(s.get("n_photons"), ",.0f", f"stage.{k}.n"), td(s.get("nit"), ".0f"),
                         td(s.get("status"), ".0f"), f"<td>{esc(s.get('message', ''))}</td>"])
        if body:
            out.append(table(["", "span", "photons", "iterations", "status", "message"], body,
                             "joint-stages"))
        if j.get("nuisance"):
            out.append(table(["nuisance", "value", "σ"], [[th(n), td(v["value"], ".5g"),
                              td(v["sigma"], ".4g")] for n, v in j["nuisance"].items()]))
        if j.get("bootstrap"):
            b = j["bootstrap"]
            out.append(f"<p>bootstrap ({b['replicates']} replicates) / analytic covariance, "
                       "whitened eigenvalues: "
                       + esc(", ".join(f"{x:.2f}" for x in b["whitened_eigenvalues_vs_analytic"])) + "</p>")
    d = rep.demo
    if d is not None and d.get("log"):
        out.append("<h3>The demo's full printout</h3><pre id=\"demo-log\">"
                   + esc("\n".join(d["log"])) + "</pre>")
    return "\n".join(out)


def _provenance(rep: Report, sources: dict | None, report_command: str | None) -> str:
    from xnav import __version__

    out = ['<h2 id="provenance">Provenance</h2>']
    rows = []
    for label, res in (("recipe", rep.recipe), ("joint", rep.joint), ("demo", rep.demo)):
        p = (res or {}).get("provenance")
        if p and (rep.demo is None or label == "demo"):     # the demo's parts: one run
            rows.append([th(f"{label}: command"), f"<td><code>{esc(p.get('command'))}</code></td>"])
            rows.append([th(f"{label}: run"), f"<td>xnav {esc(p.get('xnav_version'))}, Python "
                         f"{esc(p.get('python'))}, {esc(p.get('platform'))}, "
                         f"{esc(p.get('created_utc'))}, in {esc(p.get('cwd'))}</td>"])
    rows.append([th("report: command"), f"<td><code>{esc(report_command or '-')}</code></td>"])
    rows.append([th("report: xnav version"), f"<td>{esc(__version__)}</td>"])
    for label, (path, digest) in (sources or {}).items():
        rows.append([th(f"{label} sha256"), f"<td><code>{esc(digest)}</code> {esc(path)}</td>"])
    out.append(table(["", ""], rows, "provenance-runs"))
    hashes = {}
    for res in (rep.recipe, rep.joint):
        hashes.update((res or {}).get("input_sha256") or {})
    if hashes:
        out.append(table(["input file", "sha256"], [[f"<td>{esc(k)}</td>", f"<td><code>{esc(v)}</code></td>"]
                                                     for k, v in hashes.items()], "input-sha256",
                         "The inputs"))
    for label, res in (("recipe", rep.recipe), ("joint", rep.joint)):
        if res and res.get("settings") is not None:
            out.append(f"<details><summary>Settings ({label})</summary><pre>"
                       f"{esc(json.dumps(res['settings'], indent=1))}</pre></details>")
    return "\n".join(out)


def render(result: dict, truth_json: dict | None = None, *, sources: dict | None = None,
           report_command: str | None = None, source: str = "RESULT.json") -> str:
    """The report of ``result`` (the JSON dictionary) as one HTML string."""
    rep = model(result, truth_json, source)
    rows = summary(rep)
    kind = {"sepo": "the paper's recipe (SEPO)", "joint": "the joint estimate",
            "demo": "xnav demo: the recipe and the joint estimate"}[rep.kind]
    name = rep.pulsar[0] if rep.pulsar else ""
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>xnav report: {esc(kind)}, {esc(rep.epoch['utc'])}</title>",
        f"<style>{STYLE}</style><script>{CHECK_SCRIPT}</script></head><body>",
        f"<h1>xnav navigation report: {esc(kind)}</h1>",
        f"<p class=\"note\">{esc(name)} · t0 {esc(rep.epoch['utc'])} UTC · sections: "
        '<a href="#answer">answer</a>, <a href="#profile">profile</a>, <a href="#scans">scans</a>, '
        '<a href="#ellipses">ellipses</a>, <a href="#stages">stages</a>, '
        '<a href="#provenance">provenance</a></p>',
        _answer(rep, rows), _orbit_frame(rep), _profiles(rep), _scans(rep), _ellipses(rep, rows),
        _stages(rep),
        _provenance(rep, sources, report_command),
        '<p class="note" id="page-check"></p></body></html>']
    return "\n".join(parts)


# ---------------------------------------------------------------------- files
def load_json(path, what: str) -> dict:
    p = Path(path)
    if not p.is_file():
        raise XnavError(f"{what} {path}: no such file")
    try:
        return json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise XnavError(f"{what} {path}: not JSON ({exc}): give the file xnav wrote") from None


def sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_output(path, option: str = "-o") -> None:
    """Refuse, before any work, an output whose folder does not exist."""
    parent = Path(path).parent
    if str(parent) and not parent.is_dir():
        raise XnavError(f"{option} {path}: the folder {parent} does not exist")


def _atomic_output():
    from xnav.io.atomic import atomic_output

    return atomic_output


def write_report(result: dict, path, truth_json: dict | None = None, *,
                 sources: dict | None = None, report_command: str | None = None,
                 source: str = "RESULT.json") -> Path:
    """Render and write the report atomically (a complete file or none)."""
    import shlex
    import sys

    check_output(path, "--report")
    if report_command is None:
        report_command = shlex.join(["xnav", *sys.argv[1:]]) if sys.argv and \
            Path(sys.argv[0]).name == "xnav" else shlex.join(sys.argv)
    try:
        text = render(result, truth_json, sources=sources, report_command=report_command,
                      source=source)
    except (KeyError, TypeError, IndexError, AttributeError) as exc:
        raise XnavError(f"{source}: missing or malformed field {exc!s}: not a complete xnav "
                        "result; write it again with the current xnav") from None
    path = Path(path)
    with _atomic_output()(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return path
