"""Osculating Keplerian elements <-> Cartesian state, their Jacobian, equinoctial elements.

Elements are (a, e, i, raan, argp, M): semi-major axis (m), eccentricity, inclination,
right ascension of the ascending node, argument of perigee and mean anomaly (rad), in
the frame of the state (GCRS for xnav). Every function has a vectorised form over
(N, 6) arrays, because SEPO evaluates grids of candidate orbits.

Why it is hand-written: the conversions are a few lines of vector algebra that must
run vectorised on plain arrays (no Quantities, no per-orbit objects) and must give the
analytic Jacobian d(r, v)/d(elements), which the libraries at hand (astropy, hapsira,
Orekit through a JVM) do not give in that form.

Conventions: e = 0 leaves argp undefined and i = 0 leaves raan undefined; the state is
then still exact (argp = 0, resp. raan = 0 is returned, and M counts from the node,
resp. from the x axis). Use the modified equinoctial elements (p, f, g, h, k, L) of
Walker, Ireland & Owens (1985) for near-circular or near-equatorial orbits: they are
regular for all e < 1 and i < pi.

Precision: a round trip state -> elements -> state closes to a few units in the last
place of |r| (float64 resolves 0.9 nm at 7000 km, 7.5 nm at GEO), never 1e-9 m at GEO.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from xnav.constants import GM_EARTH_M3_S2, R_EARTH_EQ_M
from xnav.errors import XnavError

KEPLER_TOL_RAD = 1e-15
KEPLER_MAX_ITER = 50
_TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class Elements:
    """Osculating Keplerian elements: a (m), e, i, raan, argp, M (rad)."""

    a: float
    e: float
    i: float
    raan: float
    argp: float
    M: float

    def __post_init__(self):
        for name in ("a", "e", "i", "raan", "argp", "M"):
            object.__setattr__(self, name, float(getattr(self, name)))
        check_elements(self.as_array()[None, :])

    @classmethod
    def from_km_deg(cls, a_km: float, e: float, i_deg: float, raan_deg: float,
                    argp_deg: float, M_deg: float) -> "Elements":
        d = np.pi / 180.0
        return cls(a_km * 1e3, e, i_deg * d, raan_deg * d, argp_deg * d, M_deg * d)

    def to_km_deg(self) -> tuple[float, float, float, float, float, float]:
        """(a km, e, i deg, raan deg, argp deg, M deg)."""
        d = 180.0 / np.pi
        return (self.a / 1e3, self.e, self.i * d, self.raan * d, self.argp * d, self.M * d)

    def as_array(self) -> np.ndarray:
        return np.array([self.a, self.e, self.i, self.raan, self.argp, self.M])

    @classmethod
    def from_array(cls, x) -> "Elements":
        x = np.asarray(x, dtype=np.float64).reshape(6)
        return cls(*x)




# ------------------------------------------------------------------------- checks
def check_elements(el: np.ndarray, what: str = "elements") -> None:
    """Raise XnavError for NaN, e outside [0, 1), a below the Earth's surface, i outside [0, pi]."""
    el = np.asarray(el, dtype=np.float64)
    if el.ndim != 2 or el.shape[1] != 6:
        raise XnavError(f"{what}: expected 6 elements (a, e, i, raan, argp, M) per orbit, "
                        f"got shape {el.shape}")
    bad = ~np.all(np.isfinite(el), axis=1)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise XnavError(f"{what}: orbit {k} has NaN or infinite elements {el[k].tolist()}")
    e = el[:, 1]
    if np.any((e < 0) | (e >= 1)):
        k = int(np.argmax((e < 0) | (e >= 1)))
        raise XnavError(f"{what}: eccentricity e = {float(e[k]):g} (orbit {k}) is outside [0, 1); "
                        "xnav handles closed (elliptic) orbits only")
    a = el[:, 0]
    if np.any(a <= R_EARTH_EQ_M):
        k = int(np.argmax(a <= R_EARTH_EQ_M))
        raise XnavError(f"{what}: semi-major axis a = {a[k] / 1e3:.3f} km (orbit {k}) is below "
                        f"the Earth's surface ({R_EARTH_EQ_M / 1e3:.3f} km); give a in km "
                        "from the Earth's centre, not an altitude")
    inc = el[:, 2]
    if np.any((inc < 0) | (inc > np.pi)):
        k = int(np.argmax((inc < 0) | (inc > np.pi)))
        raise XnavError(f"{what}: inclination {np.degrees(inc[k]):.6f} deg (orbit {k}) is "
                        "outside [0, 180] deg")


def element_difference(a, b) -> np.ndarray:
    """``a - b`` of Keplerian element arrays (..., 6), the angles (i, raan, argp, M) wrapped
    into [-pi, pi): an estimate at M = 6.10 rad of a truth at M = 0 is 0.18 rad off, not
    6.10."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    d[..., 2:] = (d[..., 2:] + np.pi) % (2.0 * np.pi) - np.pi
    return d


def _check_mu(mu: float) -> float:
    mu = float(mu)
    if not (np.isfinite(mu) and mu > 0):
        raise XnavError(f"gravitational parameter mu = {float(mu):g} must be positive (m^3/s^2)")
    return mu


def _check_state(r, v, what="state"):
    r = np.ascontiguousarray(r, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    if r.shape != v.shape or r.shape[-1] != 3:
        raise XnavError(f"{what}: positions and velocities must both be (3,) or (N, 3), "
                        f"got {r.shape} and {v.shape}")
    r2 = r.reshape(-1, 3)
    v2 = v.reshape(-1, 3)
    bad = ~(np.all(np.isfinite(r2), axis=1) & np.all(np.isfinite(v2), axis=1))
    if np.any(bad):
        k = int(np.argmax(bad))
        raise XnavError(f"{what}: sample {k} has NaN or infinite position/velocity")
    return r2, v2


# ------------------------------------------------------------------------- Kepler
def solve_kepler(M, e) -> np.ndarray:
    """Eccentric anomaly E with E - e sin E = M, for arrays of M (rad) and 0 <= e < 1.

    Newton from Danby's start E0 = M + 0.85 e sign(sin M) (M reduced to [-pi, pi)),
    which converges for every e < 1; stops when the step is below 1e-15 rad, or below
    the float64 floor 4 ulp(pi) / (1 - e cos E) where that is larger (e -> 1 near
    perigee), and raises XnavError after 50 steps.
    Returns E continuous with the input M (same number of whole turns).
    """
    M = np.asarray(M, dtype=np.float64)
    e = np.broadcast_to(np.asarray(e, dtype=np.float64), M.shape)
    if np.any(~np.isfinite(M)) or np.any(~np.isfinite(e)) or np.any((e < 0) | (e >= 1)):
        raise XnavError("Kepler's equation needs finite M and 0 <= e < 1")
    turns = np.floor((M + np.pi) / _TWO_PI)
    Mr = M - turns * _TWO_PI  # [-pi, pi)
    E = Mr + 0.85 * e * np.sign(np.sin(Mr))
    # float64 floor of |dE|: the residual is known to a few ulp of pi (4.4e-16), divided
    # by the derivative 1 - e cos E (small near perigee for e -> 1)
    ulp = 4.0 * np.spacing(np.pi)
    active = np.ones(M.shape, dtype=bool)
    for _ in range(KEPLER_MAX_ITER):
        Ea, ea = E[active], e[active]
        d = 1.0 - ea * np.cos(Ea)
        dE = (Ea - ea * np.sin(Ea) - Mr[active]) / d
        E[active] = Ea - dE
        done = np.abs(dE) <= np.maximum(KEPLER_TOL_RAD, ulp / d)
        idx = np.flatnonzero(active)
        active[idx[done]] = False
        if not active.any():
            break
    else:
        k = int(np.flatnonzero(active.ravel())[0])
        raise XnavError(f"Kepler's equation did not converge in {KEPLER_MAX_ITER} Newton steps "
                        f"for M = {float(M.ravel()[k]):.17g}, e = {float(e.ravel()[k]):.17g}")
    return E + turns * _TWO_PI


# ------------------------------------------------------------------ rotations
def _pq(i, raan, argp):
    """Perifocal unit vectors P (to perigee) and Q, (N, 3) each."""
    ci, si = np.cos(i), np.sin(i)
    cO, sO = np.cos(raan), np.sin(raan)
    cw, sw = np.cos(argp), np.sin(argp)
    P = np.stack([cO * cw - sO * sw * ci, sO * cw + cO * sw * ci, sw * si], axis=-1)
    Q = np.stack([-cO * sw - sO * cw * ci, -sO * sw + cO * cw * ci, cw * si], axis=-1)
    return P, Q


# -------------------------------------------------------------- elements -> state
def elements_to_state_many(el, mu: float = GM_EARTH_M3_S2) -> tuple[np.ndarray, np.ndarray]:
    """(N, 6) elements -> positions (N, 3) m and velocities (N, 3) m/s."""
    el = np.atleast_2d(np.asarray(el, dtype=np.float64))
    check_elements(el)
    mu = _check_mu(mu)
    a, e, i, raan, argp, M = el.T
    E = solve_kepler(M, e)
    cE, sE = np.cos(E), np.sin(E)
    b = np.sqrt((1.0 - e) * (1.0 + e))
    x = a * (cE - e)
    y = a * b * sE
    edot = np.sqrt(mu / a**3) / (1.0 - e * cE)
    vx = -a * sE * edot
    vy = a * b * cE * edot
    P, Q = _pq(i, raan, argp)
    r = x[:, None] * P + y[:, None] * Q
    v = vx[:, None] * P + vy[:, None] * Q
    return r, v


def elements_to_state(el: Elements, mu: float = GM_EARTH_M3_S2) -> tuple[np.ndarray, np.ndarray]:
    """Elements -> position (3,) m, velocity (3,) m/s."""
    x = el.as_array() if isinstance(el, Elements) else np.asarray(el, dtype=np.float64)
    r, v = elements_to_state_many(x.reshape(1, 6), mu)
    return r[0], v[0]


# -------------------------------------------------------------- state -> elements
def state_to_elements_many(r, v, mu: float = GM_EARTH_M3_S2) -> np.ndarray:
    """Positions (N, 3) m and velocities (N, 3) m/s -> (N, 6) elements (a, e, i, raan, argp, M).

    Angles are returned in [0, 2 pi) (i in [0, pi]). Raises XnavError for a degenerate
    state (r x v = 0), an unbound orbit (e >= 1) or a semi-major axis inside the Earth.
    """
    r, v = _check_state(r, v)
    mu = _check_mu(mu)
    rn = np.linalg.norm(r, axis=1)
    v2 = np.einsum("ij,ij->i", v, v)
    h = np.cross(r, v)
    hn = np.linalg.norm(h, axis=1)
    bad = (hn <= 1e-12 * rn * np.sqrt(v2)) | (rn == 0)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise XnavError(f"state {k}: position and velocity are parallel (r x v = 0), "
                        "a radial trajectory has no orbital elements")
    energy = 0.5 * v2 - mu / rn
    if np.any(energy >= 0):
        k = int(np.argmax(energy >= 0))
        raise XnavError(f"state {k}: speed {np.sqrt(v2[k]):.3f} m/s at r = {rn[k] / 1e3:.3f} km "
                        "is at or above escape speed (e >= 1); xnav handles closed orbits only")
    a = -mu / (2.0 * energy)
    rv = np.einsum("ij,ij->i", r, v)
    evec = ((v2 - mu / rn)[:, None] * r - rv[:, None] * v) / mu
    e = np.linalg.norm(evec, axis=1)
    w = h / hn[:, None]
    inc = np.arctan2(np.hypot(w[:, 0], w[:, 1]), w[:, 2])
    raan = np.arctan2(w[:, 0], -w[:, 1])
    equatorial = np.hypot(w[:, 0], w[:, 1]) < 1e-15
    raan = np.where(equatorial, 0.0, raan)
    nvec = np.stack([np.cos(raan), np.sin(raan), np.zeros_like(raan)], axis=1)
    mvec = np.cross(w, nvec)  # in-plane, 90 deg ahead of the node
    u = np.arctan2(np.einsum("ij,ij->i", r, mvec), np.einsum("ij,ij->i", r, nvec))
    circular = e < 1e-15
    argp = np.where(circular, 0.0,
                    np.arctan2(np.einsum("ij,ij->i", evec, mvec),
                               np.einsum("ij,ij->i", evec, nvec)))
    nu = u - argp
    # eccentric anomaly from the true anomaly: atan2(sqrt(1-e^2) sin nu, e + cos nu) is
    # well conditioned for all e < 1, unlike E from (1 - r/a, r.v/sqrt(mu a)), which
    # loses digits as e -> 0; argp's error for small e cancels in u = argp + nu
    b = np.sqrt((1.0 - e) * (1.0 + e))
    E = np.where(circular, nu, np.arctan2(b * np.sin(nu), e + np.cos(nu)))
    M = E - e * np.sin(E)
    out = np.stack([a, e, inc, np.mod(raan, _TWO_PI), np.mod(argp, _TWO_PI),
                    np.mod(M, _TWO_PI)], axis=1)
    check_elements(out, what="elements of the state")
    return out


def state_to_elements(r, v, mu: float = GM_EARTH_M3_S2) -> Elements:
    """Position (3,) m and velocity (3,) m/s -> :class:`Elements`."""
    r = np.asarray(r, dtype=np.float64).reshape(1, 3)
    v = np.asarray(v, dtype=np.float64).reshape(1, 3)
    return Elements.from_array(state_to_elements_many(r, v, mu)[0])


# ---------------------------------------------------------------------- Jacobian
def jacobian_elements_to_state_many(el, mu: float = GM_EARTH_M3_S2) -> np.ndarray:
    """d(r, v)/d(a, e, i, raan, argp, M), analytic: (N, 6, 6), rows r_x..v_z, SI units."""
    el = np.atleast_2d(np.asarray(el, dtype=np.float64))
    check_elements(el)
    mu = _check_mu(mu)
    a, e, i, raan, argp, M = el.T
    E = solve_kepler(M, e)
    cE, sE = np.cos(E), np.sin(E)
    b = np.sqrt((1.0 - e) * (1.0 + e))
    n = np.sqrt(mu / a**3)
    D = 1.0 - e * cE
    x = a * (cE - e)
    y = a * b * sE
    vx = -a * n * sE / D
    vy = a * n * b * cE / D
    P, Q = _pq(i, raan, argp)
    r = x[:, None] * P + y[:, None] * Q
    v = vx[:, None] * P + vy[:, None] * Q
    rn = np.linalg.norm(r, axis=1)
    J = np.empty((el.shape[0], 6, 6))
    # a (M held fixed, so E fixed)
    J[:, :3, 0] = r / a[:, None]
    J[:, 3:, 0] = -0.5 * v / a[:, None]
    # e
    Ee = sE / D
    De = -cE + e * sE * Ee
    dx = a * (-sE * Ee - 1.0)
    dy = a * (-e / b * sE + b * cE * Ee)
    dvx = -a * n * (cE * Ee * D - sE * De) / D**2
    dvy = a * n * ((-e / b * cE - b * sE * Ee) * D - b * cE * De) / D**2
    J[:, :3, 1] = dx[:, None] * P + dy[:, None] * Q
    J[:, 3:, 1] = dvx[:, None] * P + dvy[:, None] * Q
    # i
    ci, si = np.cos(i), np.sin(i)
    cO, sO = np.cos(raan), np.sin(raan)
    cw, sw = np.cos(argp), np.sin(argp)
    Pi = np.stack([sO * sw * si, -cO * sw * si, sw * ci], axis=-1)
    Qi = np.stack([sO * cw * si, -cO * cw * si, cw * ci], axis=-1)
    J[:, :3, 2] = x[:, None] * Pi + y[:, None] * Qi
    J[:, 3:, 2] = vx[:, None] * Pi + vy[:, None] * Qi
    # raan: rotation about z
    z = np.array([0.0, 0.0, 1.0])
    J[:, :3, 3] = np.cross(z, r)
    J[:, 3:, 3] = np.cross(z, v)
    # argp: rotation about the orbit normal
    J[:, :3, 4] = x[:, None] * Q - y[:, None] * P
    J[:, 3:, 4] = vx[:, None] * Q - vy[:, None] * P
    # M: d/dM = (1/n) d/dt
    J[:, :3, 5] = v / n[:, None]
    J[:, 3:, 5] = -mu * r / (rn**3 * n)[:, None]
    return J


def jacobian_elements_to_state(el: Elements, mu: float = GM_EARTH_M3_S2) -> np.ndarray:
    """d(r, v)/d(a, e, i, raan, argp, M) (6, 6) at ``el``."""
    x = el.as_array() if isinstance(el, Elements) else np.asarray(el, dtype=np.float64)
    return jacobian_elements_to_state_many(x.reshape(1, 6), mu)[0]


def jacobian_state_to_elements_many(el, mu: float = GM_EARTH_M3_S2) -> np.ndarray:
    """d(a, e, i, raan, argp, M)/d(r, v) (N, 6, 6): the inverse of the analytic Jacobian.

    Singular for e = 0 or i = 0 (argp, raan undefined): raises XnavError there; use
    equinoctial elements for such orbits.
    """
    J = jacobian_elements_to_state_many(el, mu)
    el = np.atleast_2d(np.asarray(el, dtype=np.float64))
    if np.any(el[:, 1] < 1e-10) or np.any(np.sin(el[:, 2]) < 1e-10):
        raise XnavError("the Keplerian Jacobian is singular for circular (e = 0) or equatorial "
                        "(i = 0 or 180 deg) orbits: use equinoctial elements")
    return np.linalg.inv(J)


def jacobian_state_to_elements(el: Elements, mu: float = GM_EARTH_M3_S2) -> np.ndarray:
    x = el.as_array() if isinstance(el, Elements) else np.asarray(el, dtype=np.float64)
    return jacobian_state_to_elements_many(x.reshape(1, 6), mu)[0]


# ------------------------------------------------------------ equinoctial elements
@dataclass(frozen=True)
class EquinoctialElements:
    """Modified equinoctial elements (Walker et al. 1985): p (m), f, g, h, k, L (rad).

    p = a (1 - e^2), f + i g = e exp(i (argp + raan)), h + i k = tan(i/2) exp(i raan),
    L = raan + argp + true anomaly (true longitude). Regular at e = 0 and i = 0.
    """

    p: float
    f: float
    g: float
    h: float
    k: float
    L: float

    def as_array(self) -> np.ndarray:
        return np.array([self.p, self.f, self.g, self.h, self.k, self.L])

    @property
    def a(self) -> float:
        return self.p / (1.0 - self.f**2 - self.g**2)


def _check_equinoctial(q):
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    if q.shape[1] != 6 or not np.all(np.isfinite(q)):
        raise XnavError("equinoctial elements: expected finite (p, f, g, h, k, L) per orbit")
    e2 = q[:, 1] ** 2 + q[:, 2] ** 2
    if np.any(e2 >= 1) or np.any(q[:, 0] <= 0):
        raise XnavError("equinoctial elements: need p > 0 and f^2 + g^2 < 1 (closed orbit)")
    return q


def equinoctial_to_state_many(q, mu: float = GM_EARTH_M3_S2) -> tuple[np.ndarray, np.ndarray]:
    """(N, 6) modified equinoctial elements -> r (N, 3) m, v (N, 3) m/s."""
    q = _check_equinoctial(q)
    mu = _check_mu(mu)
    p, f, g, h, k, L = q.T
    cL, sL = np.cos(L), np.sin(L)
    al2 = h * h - k * k
    s2 = 1.0 + h * h + k * k
    w = 1.0 + f * cL + g * sL
    rad = p / w
    r = (rad / s2)[:, None] * np.stack([cL + al2 * cL + 2 * h * k * sL,
                                        sL - al2 * sL + 2 * h * k * cL,
                                        2 * (h * sL - k * cL)], axis=1)
    c = np.sqrt(mu / p) / s2
    v = -c[:, None] * np.stack([sL + al2 * sL - 2 * h * k * cL + g - 2 * f * h * k + al2 * g,
                                -cL + al2 * cL + 2 * h * k * sL - f + 2 * g * h * k + al2 * f,
                                -2 * (h * cL + k * sL + f * h + g * k)], axis=1)
    return r, v


def state_to_equinoctial_many(r, v, mu: float = GM_EARTH_M3_S2) -> np.ndarray:
    """r (N, 3), v (N, 3) -> (N, 6) modified equinoctial elements; L in [0, 2 pi)."""
    r, v = _check_state(r, v)
    mu = _check_mu(mu)
    rn = np.linalg.norm(r, axis=1)
    hv = np.cross(r, v)
    hn = np.linalg.norm(hv, axis=1)
    if np.any(hn <= 1e-12 * rn * np.linalg.norm(v, axis=1)):
        raise XnavError("state: position and velocity are parallel (r x v = 0)")
    w = hv / hn[:, None]
    if np.any(w[:, 2] <= -1.0 + 1e-12):
        raise XnavError("state: retrograde equatorial orbit (i = 180 deg) is singular in "
                        "equinoctial elements")
    p = hn**2 / mu
    hh = -w[:, 1] / (1.0 + w[:, 2])
    kk = w[:, 0] / (1.0 + w[:, 2])
    s2 = 1.0 + hh * hh + kk * kk
    fhat = np.stack([1.0 - kk * kk + hh * hh, 2 * hh * kk, -2 * kk], axis=1) / s2[:, None]
    ghat = np.stack([2 * hh * kk, 1.0 + kk * kk - hh * hh, 2 * hh], axis=1) / s2[:, None]
    v2 = np.einsum("ij,ij->i", v, v)
    rv = np.einsum("ij,ij->i", r, v)
    evec = ((v2 - mu / rn)[:, None] * r - rv[:, None] * v) / mu
    f = np.einsum("ij,ij->i", evec, fhat)
    g = np.einsum("ij,ij->i", evec, ghat)
    L = np.arctan2(np.einsum("ij,ij->i", r, ghat), np.einsum("ij,ij->i", r, fhat))
    q = np.stack([p, f, g, hh, kk, np.mod(L, _TWO_PI)], axis=1)
    if np.any(f * f + g * g >= 1):
        raise XnavError("state: the orbit is not closed (e >= 1)")
    return q


def state_to_equinoctial(r, v, mu: float = GM_EARTH_M3_S2) -> EquinoctialElements:
    """Position (3,) m and velocity (3,) m/s -> :class:`EquinoctialElements`."""
    q = state_to_equinoctial_many(np.reshape(r, (1, 3)), np.reshape(v, (1, 3)), mu)[0]
    return EquinoctialElements(*q)


def equinoctial_to_state(q, mu: float = GM_EARTH_M3_S2) -> tuple[np.ndarray, np.ndarray]:
    """:class:`EquinoctialElements` (or 6 numbers) -> position (3,) m, velocity (3,) m/s."""
    x = q.as_array() if isinstance(q, EquinoctialElements) else np.asarray(q, dtype=np.float64)
    r, v = equinoctial_to_state_many(x.reshape(1, 6), mu)
    return r[0], v[0]


def elements_to_equinoctial_many(el) -> np.ndarray:
    """Keplerian (N, 6) -> modified equinoctial (N, 6)."""
    el = np.atleast_2d(np.asarray(el, dtype=np.float64))
    check_elements(el)
    a, e, i, raan, argp, M = el.T
    E = solve_kepler(M, e)
    nu = 2.0 * np.arctan2(np.sqrt(1 + e) * np.sin(E / 2), np.sqrt(1 - e) * np.cos(E / 2))
    t = np.tan(i / 2)
    return np.stack([a * (1 - e * e), e * np.cos(argp + raan), e * np.sin(argp + raan),
                     t * np.cos(raan), t * np.sin(raan), np.mod(raan + argp + nu, _TWO_PI)],
                    axis=1)


def equinoctial_to_elements_many(q) -> np.ndarray:
    """Modified equinoctial (N, 6) -> Keplerian (N, 6) (angles in [0, 2 pi))."""
    q = _check_equinoctial(q)
    p, f, g, h, k, L = q.T
    e = np.hypot(f, g)
    inc = 2.0 * np.arctan(np.hypot(h, k))
    raan = np.arctan2(k, h)
    lon_p = np.arctan2(g, f)  # raan + argp
    argp = lon_p - raan
    nu = L - lon_p
    E = 2.0 * np.arctan2(np.sqrt(1 - e) * np.sin(nu / 2), np.sqrt(1 + e) * np.cos(nu / 2))
    M = E - e * np.sin(E)
    a = p / (1 - e * e)
    out = np.stack([a, e, inc, np.mod(raan, _TWO_PI), np.mod(argp, _TWO_PI),
                    np.mod(M, _TWO_PI)], axis=1)
    check_elements(out, what="Keplerian elements of the equinoctial set")
    return out


#: The paper's osculating elements (Zheng et al. 2019, sec. 4; its prose swaps the names
#: of RAAN and argument of perigee, its numbers follow this order), at epoch
#: ``PAPER_EPOCH_UTC_2017_09_05``, the END of the data span.
PAPER_ELEMENTS_2017_09_05 = Elements.from_km_deg(6922.8781, 0.00181017, 42.9715, 207.0229,
                                                 116.9049, 22.5215)
PAPER_EPOCH_UTC_2017_09_05 = "2017-09-05T07:59:00"
