"""Observation geometry: when the target is visible, giving good time intervals (GTIs).

Three screenings, as the paper's data reduction (its Section 3):

* **Earth occultation and elevation.** The target's elevation above the Earth's limb
  seen from the spacecraft is ``theta - rho``: ``theta`` the angle between the target
  direction ``n`` and the direction to the Earth's centre ``-r/|r|``, and
  ``rho = asin(R / |r|)`` the Earth's angular radius. The Earth is a sphere of the WGS84
  equatorial radius (the polar flattening moves the limb by at most 21 km, ~0.3 deg at
  HXMT's altitude: irrelevant next to a 12 deg limit). Occultation uses a sphere raised
  by the atmosphere height (default 100 km); the elevation limit (default 12 deg, the
  paper's ``ELV >= 12``) is measured above the solid Earth's limb.
* **South Atlantic Anomaly.** The sub-satellite point (WGS84 geodetic longitude and
  latitude, GCRS -> ITRS with :class:`xnav.earth.EarthOrientation`) inside a polygon.
  The default polygon is the Fermi-LAT SAA boundary (12 vertices, lon/lat in degrees,
  as distributed with the Fermi science tools and reused by ixpeobssim): Insight-HXMT's
  own SAA flag comes from its particle monitors and is not published as a polygon; at
  550 km (HXMT) vs 530 km (Fermi) altitude the LAT polygon is a fair stand-in. Optional
  margins before entry and after exit (HXMTDAS's T_SAA / TN_SAA cuts).
* **Extra screening** (cut-off rigidity, high background, bright Earth, which the paper
  applied partly by hand): modelled by :func:`screen_gtis`, which trims every GTI
  symmetrically so that the exposure is a given fraction of the geometric one.

Edges are found on a coarse grid (default 10 s) and refined: elevation crossings by
the secant method on the exact function (to < 1 ms), SAA crossings by bisection on the
exact polygon test (to < 10 ms). Everything is vectorised numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from xnav.constants import R_EARTH_EQ_M
from xnav.errors import XnavError

#: Fermi-LAT SAA polygon, (longitude east, latitude) in degrees.
FERMI_LAT_SAA_LONLAT_DEG = np.array([
    (33.900, -30.000), (24.500, -22.600), (-18.600, 2.500), (-25.700, 5.200),
    (-36.000, 5.200), (-42.000, 4.600), (-58.800, 0.700), (-93.100, -8.600),
    (-97.500, -9.900), (-98.500, -12.500), (-92.100, -21.700), (-86.100, -30.000),
])


@dataclass(frozen=True)
class Screening:
    """The geometric screening settings (angles in degrees and heights in m at the edges:
    this object is configuration, converted to radians where used)."""

    elevation_min_deg: float = 12.0
    atmosphere_height_m: float = 100e3
    saa_polygon_lonlat_deg: tuple = tuple(map(tuple, FERMI_LAT_SAA_LONLAT_DEG))
    saa_margin_before_s: float = 0.0
    saa_margin_after_s: float = 0.0
    use_saa: bool = True
    min_gti_s: float = 1.0
    grid_step_s: float = 10.0
    polygon_source: str = "Fermi-LAT SAA polygon (12 vertices)"

    def describe(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["saa_polygon_lonlat_deg"] = [list(p) for p in self.saa_polygon_lonlat_deg]
        return d


# ---------------------------------------------------------------- line of sight
def elevation_above_limb(r: np.ndarray, n: np.ndarray, radius: float = R_EARTH_EQ_M) -> np.ndarray:
    """Angle (rad) of direction ``n`` above the limb of a sphere of ``radius`` (m) at the
    Earth's centre, seen from GCRS positions ``r`` (N, 3) m. Negative: occulted."""
    r = np.asarray(r, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(n, dtype=np.float64)
    n = np.broadcast_to(n / np.linalg.norm(n, axis=-1, keepdims=True), r.shape)
    d = np.linalg.norm(r, axis=1)
    if np.any(d <= radius):
        raise XnavError("the spacecraft is inside the Earth (or its atmosphere sphere): "
                        "check the orbit's units (m) and elements")
    cos_theta = -np.einsum("ij,ij->i", r, n) / d
    theta = np.arccos(np.clip(cos_theta, -1.0, 1.0))
    rho = np.arcsin(radius / d)
    return theta - rho


# ---------------------------------------------------------------- SAA polygon
def point_in_polygon(lon_deg: np.ndarray, lat_deg: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd ray-casting test of points (lon, lat in degrees) against a lon/lat polygon.

    Longitudes are unwrapped around the polygon's centre so that a polygon crossing
    the 180 deg meridian also works.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    px, py = poly[:, 0], poly[:, 1]
    c = np.degrees(np.angle(np.mean(np.exp(1j * np.radians(px)))))
    px = (px - c + 180.0) % 360.0 - 180.0
    x = (np.asarray(lon_deg, dtype=np.float64) - c + 180.0) % 360.0 - 180.0
    y = np.asarray(lat_deg, dtype=np.float64)
    inside = np.zeros(x.shape, dtype=bool)
    m = px.size
    for k in range(m):
        x0, y0 = px[k], py[k]
        x1, y1 = px[(k + 1) % m], py[(k + 1) % m]
        crosses = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < xint)
    return inside


def subsatellite_lonlat(traj, t: np.ndarray, earth) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 geodetic longitude and latitude (degrees) below the spacecraft at TT ``t``."""
    from xnav.earth import itrs_to_geodetic

    r, _ = traj.interpolate(t)
    r_itrs, _ = earth.gcrs_to_itrs(t, r)
    lon, lat, _ = itrs_to_geodetic(r_itrs)
    return np.degrees(lon), np.degrees(lat)


# ---------------------------------------------------------------- intervals
def _runs(mask: np.ndarray) -> np.ndarray:
    """(K, 2) index pairs [i0, i1] of runs of True in ``mask`` (inclusive)."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.nonzero(d == 1)[0]
    stops = np.nonzero(d == -1)[0] - 1
    return np.stack([starts, stops], axis=1)


def _refine_secant(f, t0, t1, f0, f1, iters=4):
    """Roots of f between t0 and t1 (arrays) by regula falsi; f0, f1 bracket signs."""
    a, b, fa, fb = t0.copy(), t1.copy(), f0.copy(), f1.copy()
    x = a - fa * (b - a) / (fb - fa)
    for _ in range(iters):
        fx = f(x)
        left = np.sign(fx) == np.sign(fa)
        a = np.where(left, x, a)
        fa = np.where(left, fx, fa)
        b = np.where(left, b, x)
        fb = np.where(left, fb, fx)
        x = a - fa * (b - a) / (fb - fa)
    return x


def _refine_bisect(inside_fn, t_out, t_in, tol=0.005):
    """Boundary times between ``t_out`` (False) and ``t_in`` (True) by bisection."""
    a, b = t_out.copy(), t_in.copy()
    while np.any(np.abs(b - a) > tol):
        mid = 0.5 * (a + b)
        ins = inside_fn(mid)
        b = np.where(ins, mid, b)
        a = np.where(ins, a, mid)
    return 0.5 * (a + b)


def intersect_intervals(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection of two sorted, disjoint interval lists (K, 2)."""
    out = []
    i = j = 0
    while i < len(a) and j < len(b):
        lo = max(a[i, 0], b[j, 0])
        hi = min(a[i, 1], b[j, 1])
        if hi > lo:
            out.append([lo, hi])
        if a[i, 1] < b[j, 1]:
            i += 1
        else:
            j += 1
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def subtract_intervals(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` minus ``b`` (both sorted, disjoint (K, 2) lists)."""
    if len(b) == 0:
        return a.copy()
    lo = np.concatenate([[-np.inf], b[:, 1]])
    hi = np.concatenate([b[:, 0], [np.inf]])
    return intersect_intervals(a, np.stack([lo, hi], axis=1))


def _crossing_intervals(t, values, fn):
    """Intervals where a continuous function ``fn(t)`` (sampled as ``values``) is >= 0,
    edges refined by regula falsi; the span's ends are kept where the function is positive."""
    good = values >= 0
    runs = _runs(good)
    if runs.size == 0:
        return np.zeros((0, 2))
    starts = t[runs[:, 0]].copy()
    stops = t[runs[:, 1]].copy()
    # refine starts that are not the first sample
    k = runs[:, 0] > 0
    if np.any(k):
        j = runs[k, 0]
        starts[k] = _refine_secant(fn, t[j - 1], t[j], values[j - 1], values[j])
    k = runs[:, 1] < t.size - 1
    if np.any(k):
        j = runs[k, 1]
        stops[k] = _refine_secant(fn, t[j], t[j + 1], values[j], values[j + 1])
    return np.stack([starts, stops], axis=1)


def _boolean_intervals(t, inside, fn):
    """Intervals where a boolean ``fn(t)`` (sampled as ``inside``) is True, refined by bisection."""
    runs = _runs(inside)
    if runs.size == 0:
        return np.zeros((0, 2))
    starts = t[runs[:, 0]].copy()
    stops = t[runs[:, 1]].copy()
    k = runs[:, 0] > 0
    if np.any(k):
        j = runs[k, 0]
        starts[k] = _refine_bisect(fn, t[j - 1], t[j])
    k = runs[:, 1] < t.size - 1
    if np.any(k):
        j = runs[k, 1]
        stops[k] = _refine_bisect(fn, t[j + 1], t[j])
    return np.stack([starts, stops], axis=1)


@dataclass
class GoodTime:
    """The result of the geometric screening: GTIs and what removed the rest (TT s)."""

    mjdref: int
    gti: np.ndarray
    visible: np.ndarray
    saa: np.ndarray
    span: tuple[float, float]
    meta: dict = field(default_factory=dict)

    @property
    def exposure(self) -> float:
        return float(np.sum(self.gti[:, 1] - self.gti[:, 0])) if self.gti.size else 0.0

    def summary(self) -> dict:
        span = self.span[1] - self.span[0]
        vis = float(np.sum(self.visible[:, 1] - self.visible[:, 0])) if self.visible.size else 0.0
        saa = float(np.sum(self.saa[:, 1] - self.saa[:, 0])) if self.saa.size else 0.0
        return {"span_s": span, "visible_s": vis, "saa_s": saa,
                "geometric_exposure_s": self.exposure, "n_gti": int(len(self.gti)), **self.meta}


def good_time_intervals(traj, direction: np.ndarray, start: float, stop: float,
                        screening: Screening = Screening(), earth=None,
                        elevation_min_deg: float | None = None) -> GoodTime:
    """GTIs (TT s since ``traj.mjdref``) in [start, stop] when the target in ``direction``
    (unit vector, GCRS/ICRS) is above the elevation limit, not occulted by the Earth and
    its atmosphere, and the spacecraft is outside the SAA (with its margins)."""
    from xnav.earth import EarthOrientation

    traj.check_coverage(np.array([start, stop]), what="simulated span")
    if stop <= start:
        raise XnavError(f"the simulated span is empty (start {start} >= stop {stop} s)")
    n = np.asarray(direction, dtype=np.float64).ravel()
    n = n / np.linalg.norm(n)
    elev_min = np.radians(screening.elevation_min_deg if elevation_min_deg is None
                          else elevation_min_deg)
    r_occ = R_EARTH_EQ_M + screening.atmosphere_height_m
    step = screening.grid_step_s
    t = np.linspace(start, stop, int(np.ceil((stop - start) / step)) + 1)

    def vis_fn(tt):
        r, _ = traj.interpolate(tt)
        return np.minimum(elevation_above_limb(r, n, R_EARTH_EQ_M) - elev_min,
                          elevation_above_limb(r, n, r_occ))

    visible = _crossing_intervals(t, vis_fn(t), vis_fn)
    saa = np.zeros((0, 2))
    if screening.use_saa:
        if earth is None:
            earth = EarthOrientation(traj.mjdref, start, stop)
        poly = np.asarray(screening.saa_polygon_lonlat_deg, dtype=np.float64)

        def saa_fn(tt):
            lon, lat = subsatellite_lonlat(traj, tt, earth)
            return point_in_polygon(lon, lat, poly)

        saa = _boolean_intervals(t, saa_fn(t), saa_fn)
        if saa.size:
            saa = saa + np.array([-screening.saa_margin_before_s, screening.saa_margin_after_s])
            saa = _merge(saa)
    gti = subtract_intervals(visible, saa)
    if gti.size:
        gti = gti[(gti[:, 1] - gti[:, 0]) >= screening.min_gti_s]
    return GoodTime(traj.mjdref, gti, visible, saa, (float(start), float(stop)),
                    meta={"elevation_min_deg": float(np.degrees(elev_min)),
                          "atmosphere_height_m": screening.atmosphere_height_m,
                          "polygon": screening.polygon_source})


def _merge(iv: np.ndarray) -> np.ndarray:
    iv = iv[np.argsort(iv[:, 0])]
    out = [iv[0].copy()]
    for lo, hi in iv[1:]:
        if lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append(np.array([lo, hi]))
    return np.asarray(out).reshape(-1, 2)


def screen_gtis(gti: np.ndarray, factor: float) -> np.ndarray:
    """Trim every GTI equally at both ends so the total is ``factor`` of the original.

    A crude model of screening that removes time near the edges of the visibility
    windows (the paper's rigidity, bright-Earth and high-background cuts act mostly
    there). ``factor`` = 1 returns the GTIs unchanged.
    """
    gti = np.asarray(gti, dtype=np.float64).reshape(-1, 2)
    if factor >= 1.0 or gti.size == 0:
        return gti.copy()
    if factor <= 0:
        raise XnavError(f"screening factor {factor} must be in (0, 1]")
    lengths = gti[:, 1] - gti[:, 0]
    target = factor * lengths.sum()

    def total(d):
        return np.sum(np.maximum(lengths - 2 * d, 0.0))

    lo, hi = 0.0, lengths.max() / 2
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if total(mid) > target:
            lo = mid
        else:
            hi = mid
    d = 0.5 * (lo + hi)
    out = np.stack([gti[:, 0] + d, gti[:, 1] - d], axis=1)
    return out[out[:, 1] > out[:, 0]]
