"""Capsule-tissue contact (paper Section 2.1): fold shape, penetration and fold resistance.

Implements Eq. (1)-(14) once: the tissue pressure integrated over the capsule shell gives the
vertical reaction F_y(x_c, delta_max) and the horizontal resistance F_x(x_c), with the
penetration delta_max(x_c) solved from F_y = G (Eq. 13). Then Eq. (15): the piecewise-cubic
F_b fitted to F_x. The theta integral of Eq. (12)/(14) is done in closed form (the deformation
is linear in cos(theta)); the x integral by Gauss-Legendre on pieces split at every kink.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .params import CapsuleParams, Fold, FoldFit

_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)


def fold_shape(x: np.ndarray, fold: Fold | None) -> np.ndarray:
    """Eq. (1): height f(x) of the intestine surface [m]."""
    x = np.asarray(x, dtype=float)
    if fold is None or fold.h == 0.0:
        return np.zeros_like(x)
    u = x - fold.x_b
    return np.where(np.abs(u) <= fold.w, fold.h * np.cos(u / (2.0 * fold.w) * np.pi), 0.0)


def _modulus(x: np.ndarray, cp: CapsuleParams, fold: Fold | None) -> np.ndarray:
    """E(x) of Eq. (9): the fold's modulus on the fold, the substrate's elsewhere."""
    if fold is None or fold.h == 0.0:
        return np.full_like(x, cp.E)
    return np.where(np.abs(x - fold.x_b) <= fold.w, fold.E, cp.E)


def _integrands(x: np.ndarray, x_c: float, delta_max: float, cp: CapsuleParams,
                fold: Fold | None) -> tuple[np.ndarray, np.ndarray]:
    """Per unit length of x: the theta integrals of Eq. (12) and Eq. (14).

    With a = f - R + delta_max, the deformation (Eq. 7) is a + rho cos(theta) where positive,
    i.e. for |theta| < alpha (Eq. 5); so
      int sigma cos(theta) rho dtheta = E rho (2 a sin(alpha) + rho (alpha + sin(alpha)cos(alpha))) / (H+f)
      int sigma rho tan(phi) dtheta   = E rho tan(phi) (2 a alpha + 2 rho sin(alpha)) / (H+f)
    and rho tan(phi) = -(x - x_c) on the head, -(x - x_c + L) on the tail, 0 on the cylinder
    (Eq. 2 and 11), which removes the 1/cos(phi) singularity at the poles.
    """
    R, L = cp.R, cp.L
    u = x - x_c
    head = u > 0.0
    tail = u < -L
    uu = np.where(head, u, np.where(tail, u + L, 0.0))
    rho = np.sqrt(np.maximum(R * R - uu * uu, 0.0))                      # Eq. (2)
    rho_tan_phi = -uu                                                   # Eq. (11) times rho
    f = fold_shape(x, fold)
    d = R - delta_max - f                                               # Eq. (4)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(rho > 0.0, d / rho, 2.0)
    alpha = np.arccos(np.clip(ratio, -1.0, 1.0))                        # Eq. (5)
    alpha = np.where(ratio >= 1.0, 0.0, alpha)
    a = f - R + delta_max
    scale = _modulus(x, cp, fold) / (cp.H + f)                          # Eq. (8)-(9)
    sa, ca = np.sin(alpha), np.cos(alpha)
    iy = scale * rho * (2.0 * a * sa + rho * (alpha + sa * ca))         # Eq. (10), (12)
    ix = scale * rho_tan_phi * (2.0 * a * alpha + 2.0 * rho * sa)       # Eq. (10), (14)
    return iy, ix


def _pieces(x_c: float, delta_max: float, cp: CapsuleParams,
            fold: Fold | None) -> list[tuple[float, float]]:
    lo, hi = x_c - cp.L - cp.R, x_c + cp.R
    cuts = {lo, hi, x_c - cp.L, x_c}
    # Where the flat substrate's contact ends on head and tail (d = rho), the integrand has a
    # (rho - d)^1.5 kink: cut there too, so that quadrature stays exact to round-off on the flat.
    d_flat = cp.R - delta_max
    if 0.0 < d_flat < cp.R:
        u = math.sqrt(cp.R**2 - d_flat**2)
        cuts |= {x_c + u, x_c - cp.L - u}
    if fold is not None and fold.h > 0.0:
        cuts |= {fold.x_b - fold.w, fold.x_b + fold.w}
    pts = sorted(c for c in cuts if lo <= c <= hi)
    return [(a, b) for a, b in zip(pts[:-1], pts[1:]) if b > a]


def reaction_forces(x_c: float, delta_max: float, cp: CapsuleParams,
                    fold: Fold | None) -> tuple[float, float]:
    """(F_y, F_x) of Eq. (12) and (14) [N] for a capsule head at x_c pressed delta_max deep."""
    fy = fx = 0.0
    for a, b in _pieces(x_c, delta_max, cp, fold):
        x = 0.5 * (b - a) * _GL_X + 0.5 * (a + b)
        iy, ix = _integrands(x, x_c, delta_max, cp, fold)
        fy += 0.5 * (b - a) * float(_GL_W @ iy)
        fx += 0.5 * (b - a) * float(_GL_W @ ix)
    return fy, fx


def penetration(x_c: float, cp: CapsuleParams, fold: Fold | None) -> float:
    """delta_max(x_c) [m] solving F_y(x_c, delta_max) = G (Eq. 13) by Brent's method.

    F_y grows monotonically with delta_max. On a fold the capsule may ride above the
    substrate level (delta_max < 0), so the bracket is [-h, R]: at -h nothing touches.
    """
    G = cp.G

    def residual(d: float) -> float:
        return reaction_forces(x_c, d, cp, fold)[0] - G

    hi = cp.R
    if residual(hi) < 0.0:
        raise ValueError(f"tissue cannot carry the capsule weight G = {G:g} N at x_c = {x_c:g} m "
                         f"(E = {cp.E:g} Pa, H = {cp.H:g} m)")
    # The root is a fraction of a millimetre: tighten the bracket before Brent.
    lo = -(fold.h if fold is not None else 0.0) - 1e-9
    while hi - lo > 1e-3 * cp.R and residual(0.5 * (lo + hi)) > 0.0:
        hi = 0.5 * (lo + hi)
    return brentq(residual, lo, hi, xtol=1e-15, rtol=1e-13, maxiter=200)


def horizontal_resistance(x_c: float, cp: CapsuleParams, fold: Fold | None) -> float:
    """F_x(x_c) of Eq. (14) [N], negative while the head climbs the fold."""
    return reaction_forces(x_c, penetration(x_c, cp, fold), cp, fold)[1]


def tabulate_resistance(fold: Fold | None, cp: CapsuleParams | None = None,
                        x: np.ndarray | None = None, step: float = 0.02e-3) -> tuple[np.ndarray, np.ndarray]:
    """F_x on a grid of x_c covering every capsule position that can touch the fold."""
    cp = cp or CapsuleParams()
    if x is None:
        if fold is None:
            x = np.linspace(0.0, 0.03, 31)
        else:
            x = np.arange(fold.x_b - fold.w - cp.R, fold.x_b + fold.w + cp.L + cp.R + step, step)
    fx = np.array([horizontal_resistance(float(xc), cp, fold) for xc in x])
    return np.asarray(x, float), fx


# --- Eq. (15): the piecewise-cubic approximation -------------------------------------------

def fold_force_b(x_c: np.ndarray, fit: FoldFit) -> np.ndarray:
    """F_b(x_c) of Eq. (15) [N], vectorised: the FoldPPoly of `fit_to_ppoly`, where Eq. (15) is
    written (once), evaluated at x_c (same shape)."""
    x = np.asarray(x_c, dtype=float)
    return np.reshape(fit_to_ppoly(fit)(x), np.shape(x))


@dataclass(frozen=True)
class FoldPPoly:
    """A fold force as a piecewise cubic: on [breaks[i], breaks[i+1]) it is
    sum_j coef[i, j] (x_c - breaks[i])**j; zero outside [breaks[0], breaks[-1]).
    `contact[i]` is 1 where the capsule touches a fold (H_fold of Eq. 24)."""

    breaks: np.ndarray
    coef: np.ndarray
    contact: np.ndarray

    @staticmethod
    def empty() -> "FoldPPoly":
        return FoldPPoly(np.zeros(0), np.zeros((0, 4)), np.zeros(0, dtype=np.int64))

    def __call__(self, x_c: np.ndarray) -> np.ndarray:
        x = np.atleast_1d(np.asarray(x_c, dtype=float))
        out = np.zeros_like(x)
        if len(self.breaks) < 2:
            return out
        i = np.searchsorted(self.breaks, x, side="right") - 1
        inside = (i >= 0) & (i < len(self.coef))
        ii = np.clip(i, 0, len(self.coef) - 1)
        s = x - self.breaks[ii]
        c = self.coef[ii]
        val = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * c[:, 3]))
        out[inside] = val[inside]
        return out


def _shift_poly(c: np.ndarray, d: float) -> np.ndarray:
    """Coefficients of p(s + d) given those of p(s) (ascending, cubic)."""
    c0, c1, c2, c3 = c
    return np.array([c0 + c1 * d + c2 * d**2 + c3 * d**3, c1 + 2 * c2 * d + 3 * c3 * d**2,
                     c2 + 3 * c3 * d, c3])


def fit_to_ppoly(fit: FoldFit) -> FoldPPoly:
    """Eq. (15) as a FoldPPoly: F_b1 on [g_b, g_b + l_b), F_b2 up to g_b + m_b, 0 on the top,
    F_b3 from g_l, F_b4 from g_l + m_b - l_b to g_l + m_b. The one place Eq. (15) is written."""
    b0, b1, b2 = fit.beta
    e0, e1, e2 = fit.eta
    g_b, l_b, m_b, g_l = fit.g_b, fit.l_b, fit.m_b, fit.g_l
    # Each piece in its local variable s = x - left break.
    p1 = -np.array([0.0, b0, b1, b2])                                     # -F_b1, origin g_b
    p2 = -_shift_poly(np.array([0.0, e0, e1, e2]), l_b - m_b)             # -F_b2, origin g_b + l_b
    p_top = np.zeros(4)
    p3 = np.array([0.0, -e0, e1, -e2])                                    # F_b3, origin g_l
    p4 = _shift_poly(np.array([0.0, -b0, b1, -b2]), -l_b)                 # F_b4, origin g_l + m_b - l_b
    breaks = [g_b, g_b + l_b, g_b + m_b, g_l, g_l + m_b - l_b, g_l + m_b]
    pieces = [p1, p2, p_top, p3, p4]
    keep = [i for i in range(5) if breaks[i + 1] > breaks[i]]
    b = [breaks[keep[0]]] + [breaks[i + 1] for i in keep]
    return FoldPPoly(np.array(b), np.array([pieces[i] for i in keep]), np.ones(len(keep), dtype=np.int64))


def table_to_ppoly(x: np.ndarray, fx: np.ndarray) -> FoldPPoly:
    """A tabulated F_x as a C2 cubic spline on its support (F_x = 0 at both ends)."""
    from scipy.interpolate import CubicSpline

    nz = np.nonzero(np.abs(fx) > 1e-9 * max(1e-30, np.max(np.abs(fx))))[0]
    if len(nz) == 0:
        return FoldPPoly.empty()
    lo, hi = max(nz[0] - 1, 0), min(nz[-1] + 1, len(x) - 1)
    xs, ys = x[lo:hi + 1], fx[lo:hi + 1]
    cs = CubicSpline(xs, ys)
    coef = cs.c[::-1].T.copy()                      # scipy stores descending powers
    return FoldPPoly(xs.copy(), coef, np.ones(len(coef), dtype=np.int64))


def merge_ppolys(parts: list[FoldPPoly]) -> FoldPPoly:
    """Sum of several fold forces (a fold train) as one FoldPPoly."""
    parts = [p for p in parts if len(p.breaks) >= 2]
    if not parts:
        return FoldPPoly.empty()
    if len(parts) == 1:
        return parts[0]
    br = np.unique(np.concatenate([p.breaks for p in parts]))
    coef = np.zeros((len(br) - 1, 4))
    contact = np.zeros(len(br) - 1, dtype=np.int64)
    for i in range(len(br) - 1):
        a = br[i]
        mid = 0.5 * (br[i] + br[i + 1])
        for p in parts:
            j = np.searchsorted(p.breaks, mid, side="right") - 1
            if 0 <= j < len(p.coef):
                coef[i] += _shift_poly(p.coef[j], a - p.breaks[j])
                contact[i] = 1
    return FoldPPoly(br, coef, contact)


def _cubic_lsq(s: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Least squares y ~ c1 s + c2 s^2 + c3 s^3 (no constant: the fit passes through 0)."""
    M = np.stack([s, s**2, s**3], axis=1)
    c, *_ = np.linalg.lstsq(M, y, rcond=None)
    return c, float(np.sum((M @ c - y) ** 2))


def fit_fold_force(x: np.ndarray, fx: np.ndarray, source: str = "") -> FoldFit:
    """Fit Eq. (15) to a tabulated F_x(x_c).

    The turning points come from the curve: g_b where F_x first leaves zero, g_b + m_b where the
    climbing resistance returns to zero, g_l where the descending push begins, g_l + m_b where it
    ends. The descent is the climb mirrored (Eq. 15 uses one set of beta, eta for both), so both
    halves are fitted together: l_b by a scan, beta and eta by linear least squares at each l_b.
    """
    x, fx = np.asarray(x, float), np.asarray(fx, float)
    peak = float(np.max(np.abs(fx)))
    if peak == 0.0:
        raise ValueError("F_x is zero everywhere: nothing to fit (flat substrate)")
    tol = 1e-4 * peak
    neg = np.nonzero(fx < -tol)[0]
    pos = np.nonzero(fx > tol)[0]
    if len(neg) == 0 or len(pos) == 0:
        raise ValueError("F_x needs a climbing (negative) and a descending (positive) part")

    def edge(i_in: int, i_out: int) -> float:
        # linear interpolation of the zero between a sample inside and one outside
        xa, xb, ya, yb = x[i_out], x[i_in], fx[i_out], fx[i_in]
        return float(xa if ya == yb else xa + (xb - xa) * (0.0 - ya) / (yb - ya)) if abs(ya) > 0 else float(xa)

    g_b = float(x[max(neg[0] - 1, 0)])
    top = float(x[min(neg[-1] + 1, len(x) - 1)])
    g_l = float(x[max(pos[0] - 1, 0)])
    end = float(x[min(pos[-1] + 1, len(x) - 1)])
    m_b = 0.5 * ((top - g_b) + (end - g_l))
    # climb samples in s = x - g_b; descent samples mirrored onto the climb: F(g_l + m_b - s) = -F_climb(g_b + s)
    sc = x[(x >= g_b) & (x <= g_b + m_b)] - g_b
    yc = -fx[(x >= g_b) & (x <= g_b + m_b)]
    sd = (g_l + m_b) - x[(x >= g_l) & (x <= g_l + m_b)]
    yd = fx[(x >= g_l) & (x <= g_l + m_b)]
    s_all, y_all = np.concatenate([sc, sd]), np.concatenate([yc, yd])
    best = None
    for l_b in np.linspace(0.02 * m_b, 0.98 * m_b, 197):
        m1 = s_all < l_b
        beta, r1 = _cubic_lsq(s_all[m1], y_all[m1])
        eta, r2 = _cubic_lsq(s_all[~m1] - m_b, y_all[~m1])
        if best is None or r1 + r2 < best[0]:
            best = (r1 + r2, l_b, beta, eta)
    assert best is not None   # 197 candidates tried
    _, l_b, beta, eta = best
    fit = FoldFit(g_b=g_b, l_b=float(l_b), m_b=float(m_b), g_l=g_l,
                  beta=(float(beta[0]), float(beta[1]), float(beta[2])),
                  eta=(float(eta[0]), float(eta[1]), float(eta[2])), source=source)
    err = fold_force_b(x, fit) - fx
    return FoldFit(**{**fit.__dict__, "rms_error": float(np.sqrt(np.mean(err**2))),
                      "max_error": float(np.max(np.abs(err)))})


__all__ = ["fold_shape", "reaction_forces", "penetration", "horizontal_resistance",
           "tabulate_resistance", "fold_force_b", "FoldPPoly", "fit_to_ppoly", "table_to_ppoly",
           "merge_ppolys", "fit_fold_force"]
