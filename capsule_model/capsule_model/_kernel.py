"""The event-located integrator of Eq. (17)-(19), compiled with numba.

State y = (x_c, v_c, x_r, v_r). Discrete state: h1, h2 (contact with k1, k2, Eq. 22-23),
slide (0 stuck, +1 sliding forward, -1 backward: Eq. 18 / H_vel of Eq. 25) and seg (piece of
the fold force in which x_c lies). Between events the right-hand side is smooth and is
integrated by Dormand-Prince 5(4) with its 4th-order dense output; every switching surface is
located by root finding on the dense output, and the step is then redone exactly to the event
so that no discontinuity is ever stepped over. Output samples on a fixed time grid and the
states at each excitation period (Poincare section) come from the dense output.

This module is the only place the equations of motion are written; dynamics.py wraps it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# Indices into the parameter vector P.
P_MM, P_MC, P_K, P_C, P_K1, P_K2, P_G1, P_G2, P_MUG = range(9)
N_PARAMS = 9

# Event kinds (same numbering as capsule_msgs/HybridEvent).
EV_K1_BEGIN, EV_K1_END, EV_K2_BEGIN, EV_K2_END = 0, 1, 2, 3
EV_STICK, EV_SLIP_FWD, EV_SLIP_BWD, EV_REVERSE = 4, 5, 6, 7
EV_FOLD_BEGIN, EV_FOLD_END, EV_FOLD_SEGMENT = 8, 9, 10

TWO_PI = 2.0 * math.pi

# Status codes returned by the kernel.
ST_DONE, ST_EVENTS_FULL, ST_POINCARE_FULL, ST_ZENO, ST_STEP_TOO_SMALL = 0, 1, 2, 3, 4

# Dormand-Prince 5(4) tableau (as in scipy.integrate.RK45).
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]])
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]])


@njit(cache=True, inline="always")
def interaction_force(x_r, v_r, h1, h2, P):
    """F_i of Eq. (17) with the contact state given explicitly (h1: x_r >= g1, h2: x_r <= -g2)."""
    f = P[P_K] * x_r + P[P_C] * v_r
    if h1:
        f += P[P_K1] * (x_r - P[P_G1])
    if h2:
        f += P[P_K2] * (x_r + P[P_G2])
    return f


@njit(cache=True, inline="always")
def fold_force(x_c, seg, breaks, coef):
    """Fold force at x_c evaluated on piece seg of the piecewise cubic (0 outside)."""
    if seg < 0 or seg >= coef.shape[0]:
        return 0.0
    s = x_c - breaks[seg]
    return coef[seg, 0] + s * (coef[seg, 1] + s * (coef[seg, 2] + s * coef[seg, 3]))


@njit(cache=True, inline="always")
def friction_force(f_net, slide, P):
    """F_f of Eq. (18): -slide mu G while sliding, -(F_i + F_x) while stuck."""
    if slide == 0:
        return -f_net
    return -slide * P[P_MUG]


@njit(cache=True, inline="always")
def mode_index(h1, h2, slide, contact):
    """Table 3 operation mode: 6 sigma + 2 delta + theta."""
    sigma = 1 if h1 else (2 if h2 else 0)
    delta = 0 if slide == 0 else (1 if slide > 0 else 2)
    return 6 * sigma + 2 * delta + (1 if contact else 0)


@njit(cache=True)
def segment_of(x_c, breaks):
    """Index i with breaks[i] <= x_c < breaks[i+1]; -1 before, len(breaks)-1 after."""
    n = breaks.shape[0]
    if n < 2:
        return -1
    return np.searchsorted(breaks, x_c, side="right") - 1 if x_c < breaks[n - 1] else n - 1


@njit(cache=True, inline="always")
def _rhs(tau, y, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, out):
    """Eq. (19) in (x_c, v_c, x_r, v_r): m_m x_m'' = F_e - F_i, m_c x_c'' = F_i + F_x + F_f."""
    x_c, v_c, x_r, v_r = y[0], y[1], y[2], y[3]
    amp = A0 + dA * tau
    phase = ph0 + 2.0 * math.pi * (f0 * tau + 0.5 * df * tau * tau)
    f_e = amp * math.sin(phase)                                      # Eq. (16)
    f_i = interaction_force(x_r, v_r, h1, h2, P)                     # Eq. (17)
    if slide == 0:
        a_c = 0.0
    else:
        a_c = (f_i + fold_force(x_c, seg, breaks, coef) - slide * P[P_MUG]) / P[P_MC]   # Eq. (18)-(19)
    a_m = (f_e - f_i) / P[P_MM]
    out[0] = v_c if slide != 0 else 0.0
    out[1] = a_c
    out[2] = v_r
    out[3] = a_m - a_c


@njit(cache=True, inline="always")
def _event_value(k, y, h1, h2, slide, seg, P, breaks, coef):
    """Switching function k; the event fires when it becomes positive."""
    if k == 0:                                  # k1 contact boundary x_r = g1
        return (y[2] - P[P_G1]) if h1 == 0 else (P[P_G1] - y[2])
    if k == 1:                                  # k2 contact boundary x_r = -g2
        return -(y[2] + P[P_G2]) if h2 == 0 else (y[2] + P[P_G2])
    if k == 2:
        if slide != 0:                          # velocity returns through zero
            return -slide * y[1]
        f_net = interaction_force(y[2], y[3], h1, h2, P) + fold_force(y[0], seg, breaks, coef)
        return abs(f_net) - P[P_MUG]            # break-away from stick
    # Fold breakpoints: while sliding forward (backward) x_c only increases (decreases), so only the
    # breakpoint ahead (behind) can be crossed; the other side's sign is round-off and is ignored.
    nb = breaks.shape[0]
    if k == 3:                                  # next breakpoint ahead
        if slide <= 0 or nb < 2 or seg >= nb - 1:
            return -1.0
        return y[0] - breaks[seg + 1]
    if slide >= 0 or nb < 2 or seg < 0:         # k == 4: breakpoint behind
        return -1.0
    return breaks[seg] - y[0]


@njit(cache=True, inline="always")
def _event_rate(k, y, dy, h1, h2, slide, seg, P, breaks, coef):
    """Time derivative of switching function k along the flow (dy = f(t, y))."""
    if k == 0:
        return dy[2] if h1 == 0 else -dy[2]
    if k == 1:
        return -dy[2] if h2 == 0 else dy[2]
    if k == 2:
        if slide != 0:
            return -slide * dy[1]
        f_net = interaction_force(y[2], y[3], h1, h2, P) + fold_force(y[0], seg, breaks, coef)
        kappa = P[P_K] + h1 * P[P_K1] + h2 * P[P_K2]
        rate = kappa * dy[2] + P[P_C] * dy[3]
        return rate if f_net >= 0.0 else -rate
    if k == 3:
        return dy[0]
    return -dy[0]


@njit(cache=True, inline="always")
def _hermite_may_cross(g_a, g_b, r_a, r_b, d):
    """Whether a switching function with values g_a, g_b <= 0 and rates r_a > 0 > r_b at the ends of
    a scan interval of length d can exceed zero inside it. The cubic Hermite interpolant bounds it:
    on scan intervals of 1/12 of the fastest period its error is below 2e-4 of the local amplitude,
    so a maximum estimated below -5 % of that amplitude cannot reach zero."""
    m0, m1 = r_a * d, r_b * d
    best = max(g_a, g_b)
    for i in range(1, 16):
        s = i / 16.0
        s2 = s * s
        s3 = s2 * s
        h = (2 * s3 - 3 * s2 + 1) * g_a + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * g_b + (s3 - s2) * m1
        if h > best:
            best = h
    scale = max(abs(g_a), abs(g_b), abs(m0), abs(m1))
    return best > -0.05 * scale


@njit(cache=True, inline="always")
def _lin_extremum(k, lo, hi, r_lo, r_hi, L, slide, h1, h2, seg, P, breaks, coef, tau0, A0, ph0, f0,
                  yev, dyev):
    """Time in [lo, hi] where the rate of switching function k changes sign (+ to -): a local maximum."""
    side = 0
    for _ in range(60):
        if hi - lo <= 1e-13 * max(1.0, hi):
            break
        m = hi - r_hi * (hi - lo) / (r_hi - r_lo) if r_hi != r_lo else 0.5 * (lo + hi)
        if not (lo < m < hi):
            m = 0.5 * (lo + hi)
        _lin_eval(m, L, slide, P[P_MM], yev)
        _rhs(tau0 + m, yev, A0, 0.0, ph0, f0, 0.0, h1, h2, slide, seg, P, breaks, coef, dyev)
        r = _event_rate(k, yev, dyev, h1, h2, slide, seg, P, breaks, coef)
        if r > 0.0:
            lo, r_lo = m, r
            if side == -1:
                r_hi *= 0.5
            side = -1
        else:
            hi, r_hi = m, r
            if side == 1:
                r_lo *= 0.5
            side = 1
    return 0.5 * (lo + hi)


@njit(cache=True, inline="always")
def _dense_coeffs(K, Q):
    """Q[i, j]: coefficient of theta^(j+1) of component i in the 4th-order interpolant."""
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for s in range(7):
                acc += K[s, i] * _P[s, j]
            Q[i, j] = acc


@njit(cache=True, inline="always")
def _dense(y0, Q, h, theta, out):
    """4th-order Dormand-Prince interpolant at t0 + theta h."""
    for i in range(4):
        out[i] = y0[i] + h * theta * (Q[i, 0] + theta * (Q[i, 1] + theta * (Q[i, 2] + theta * Q[i, 3])))


@njit(cache=True, inline="always")
def _step(tau, y, h, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K, ynew, tmp):
    """One Dormand-Prince step; K[0] must hold f(tau, y). Returns the error-norm numerator terms in ynew/K."""
    for s in range(1, 6):
        for i in range(4):
            acc = 0.0
            for j in range(s):
                acc += _A[s, j] * K[j, i]
            tmp[i] = y[i] + h * acc
        _rhs(tau + _C[s] * h, tmp, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K[s])
    for i in range(4):
        acc = 0.0
        for j in range(6):
            acc += _B[j] * K[j, i]
        ynew[i] = y[i] + h * acc
    if slide == 0:
        ynew[1] = 0.0
    _rhs(tau + h, ynew, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K[6])


@njit(cache=True, inline="always")
def _phase_at(tau, ph0, f0, df):
    return ph0 + 2.0 * math.pi * (f0 * tau + 0.5 * df * tau * tau)


@njit(cache=True)
def _tau_of_phase(target, ph0, f0, df, lo, hi):
    """Time in [lo, hi] at which the (monotone) phase reaches target."""
    a = math.pi * df
    b = 2.0 * math.pi * f0
    c = ph0 - target
    if abs(a) * (hi * hi) < 1e-12 * abs(b) * hi:
        return -c / b
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        disc = 0.0
    r = (-b + math.sqrt(disc)) / (2.0 * a)
    if r < lo - 1e-12 or r > hi + 1e-12:
        r = (-b - math.sqrt(disc)) / (2.0 * a)
    return min(max(r, lo), hi)



# --- Closed-form propagation in the linear modes -----------------------------------------------
# Where the fold force is zero on the current piece (or the shell is stuck, so x_c is fixed) and A, f
# are constant, Eq. (17)-(19) are linear with constant coefficients: x_r obeys a driven damped
# oscillator u'' + 2 sigma u' + w^2 u = a sin(theta) + b, and the total momentum
# m_m v_m + m_c v_c changes only by F_e and the Coulomb force. Its exact solution replaces the
# Runge-Kutta steps there; events are located on it by scanning and Illinois root refinement.
# L holds the coefficients: see _lin_setup.
L_US, L_PP, L_QP, L_SIG, L_WD, L_C1, L_C2, L_OM, L_TH0, L_X0, L_P0, L_A, L_SMUG, L_MTOT, L_XC0, L_ST0, L_CT0 = \
    range(17)
N_LIN = 17


@njit(cache=True, inline="always")
def _lin_setup(h1, h2, slide, P, A, f, th0, y, L):
    """Coefficients of the exact solution from state y at tau = 0; False if not underdamped enough."""
    m_m, m_c = P[P_MM], P[P_MC]
    kappa = P[P_K] + h1 * P[P_K1] + h2 * P[P_K2]
    beta = -h1 * P[P_K1] * P[P_G1] + h2 * P[P_K2] * P[P_G2]        # F_i = kappa x_r + c v_r + beta
    if slide == 0:
        minv = 1.0 / m_m
        b = -beta * minv
    else:
        minv = 1.0 / m_m + 1.0 / m_c
        b = -beta * minv + slide * P[P_MUG] / m_c
    w2 = kappa * minv
    sig = 0.5 * P[P_C] * minv
    if w2 <= 0.0 or sig * sig >= 0.81 * w2:
        return False
    wd = math.sqrt(w2 - sig * sig)
    om = 2.0 * math.pi * f
    a = A / m_m
    dd = w2 - om * om
    D = dd * dd + (2.0 * sig * om) ** 2
    if D <= 1e-12 * w2 * w2:          # undamped resonance: no bounded particular solution
        return False
    pp = a * dd / D
    qp = -a * 2.0 * sig * om / D
    us = b / w2
    st, ct = math.sin(th0), math.cos(th0)
    u_h0 = y[2] - (us + pp * st + qp * ct)
    w_h0 = y[3] - om * (pp * ct - qp * st)
    L[L_US], L[L_PP], L[L_QP], L[L_SIG], L[L_WD] = us, pp, qp, sig, wd
    L[L_C1] = u_h0
    L[L_C2] = (w_h0 + sig * u_h0) / wd
    L[L_OM], L[L_TH0], L[L_A] = om, th0, A
    mtot = m_m + m_c
    L[L_MTOT] = mtot
    L[L_X0] = mtot * y[0] + m_m * y[2]                 # m_m x_m + m_c x_c
    L[L_P0] = mtot * y[1] + m_m * y[3]                 # m_m v_m + m_c v_c
    L[L_SMUG] = slide * P[P_MUG]
    L[L_XC0] = y[0]
    L[L_ST0], L[L_CT0] = st, ct                        # sin, cos of th0, once per piece
    return True


@njit(cache=True, inline="always")
def _lin_eval(tau, L, slide, m_m, out):
    """State (x_c, v_c, x_r, v_r) at tau on the exact solution."""
    th = L[L_TH0] + L[L_OM] * tau
    st, ct = math.sin(th), math.cos(th)
    e = math.exp(-L[L_SIG] * tau)
    cs, sn = math.cos(L[L_WD] * tau), math.sin(L[L_WD] * tau)
    c1, c2 = L[L_C1], L[L_C2]
    uh = e * (c1 * cs + c2 * sn)
    u = L[L_US] + L[L_PP] * st + L[L_QP] * ct + uh
    w = L[L_OM] * (L[L_PP] * ct - L[L_QP] * st) + e * (L[L_WD] * (c2 * cs - c1 * sn)) - L[L_SIG] * uh
    out[2] = u
    out[3] = w
    if slide == 0:
        out[0] = L[L_XC0]
        out[1] = 0.0
    else:
        om, A = L[L_OM], L[L_A]
        st0, ct0 = L[L_ST0], L[L_CT0]
        ptot = L[L_P0] + A / om * (ct0 - ct) - L[L_SMUG] * tau
        X = L[L_X0] + L[L_P0] * tau + A / om * (tau * ct0 - (st - st0) / om) - 0.5 * L[L_SMUG] * tau * tau
        out[0] = (X - m_m * u) / L[L_MTOT]
        out[1] = (ptot - m_m * w) / L[L_MTOT]


@njit(cache=True, inline="always")
def _piece_is_zero(seg, coef):
    if seg < 0 or seg >= coef.shape[0]:
        return True
    return coef[seg, 0] == 0.0 and coef[seg, 1] == 0.0 and coef[seg, 2] == 0.0 and coef[seg, 3] == 0.0


@njit(cache=True, inline="always")
def _lin_refine(k, lo, hi, g_lo, g_hi, L, slide, h1, h2, seg, P, breaks, coef, yev):
    """Illinois regula falsi on [lo, hi] with g(lo) <= 0 < g(hi); returns a time with g > 0 just past the root."""
    side = 0
    for _ in range(80):
        if hi - lo <= 1e-14 * max(1.0, hi):
            break
        if g_hi - g_lo != 0.0:
            m = hi - g_hi * (hi - lo) / (g_hi - g_lo)
        else:
            m = 0.5 * (lo + hi)
        if not (lo < m < hi):
            m = 0.5 * (lo + hi)
        _lin_eval(m, L, slide, P[P_MM], yev)
        g = _event_value(k, yev, h1, h2, slide, seg, P, breaks, coef)
        if g > 0.0:
            hi, g_hi = m, g
            if side == 1:
                g_lo *= 0.5
            side = 1
        else:
            lo, g_lo = m, g
            if side == -1:
                g_hi *= 0.5
            side = -1
    return hi


@njit(cache=True)
def slide_from_rest(f_net, P):
    """Eq. (18) at v_c = 0: 0 (stick) if |F_i + F_x| < mu G, else the direction of break-away."""
    if abs(f_net) < P[P_MUG]:
        return 0
    return 1 if f_net > 0.0 else -1


@njit(cache=True)
def apply_event(k_ev, y, d, P, breaks, coef, contact):
    """The discrete transition at switching surface k_ev (Eq. 17, 18, 22-24), in place on the state y
    and the discrete state d = (h1, h2, slide, seg). Returns (event kind, mode before, mode after)."""
    h1, h2, slide, seg = d[0], d[1], d[2], d[3]
    contact_before = 1 if (seg >= 0 and seg < contact.shape[0] and contact[seg] == 1) else 0
    m_before = mode_index(h1, h2, slide, contact_before)
    # The located state lies on the switching surface to round-off; put it exactly there so that
    # the surface just left is not found again from the wrong side.
    if k_ev == 0:
        h1 = 1 - h1
        y[2] = P[P_G1]
        kind = EV_K1_BEGIN if h1 == 1 else EV_K1_END
    elif k_ev == 1:
        h2 = 1 - h2
        y[2] = -P[P_G2]
        kind = EV_K2_BEGIN if h2 == 1 else EV_K2_END
    elif k_ev == 2:
        f_net = interaction_force(y[2], y[3], h1, h2, P) + fold_force(y[0], seg, breaks, coef)
        if slide != 0:
            y[1] = 0.0                          # v_c reached zero: stick or reverse (Eq. 18)
            new = slide_from_rest(f_net, P)
            # The shell decelerated to rest, so F_i + F_x was below mu G in the direction of
            # motion; a value at or past mu G that way is the corner v_c = 0 with |F| = mu G
            # met at once (round-off): the shell sticks, and breaks away if |F| keeps rising.
            slide = 0 if new == slide else new
            kind = EV_STICK if slide == 0 else EV_REVERSE
        else:                                   # break-away: |F_i + F_x| reached mu G
            slide = 1 if f_net > 0.0 else -1
            kind = EV_SLIP_FWD if slide > 0 else EV_SLIP_BWD
    else:
        if k_ev == 3:
            y[0] = breaks[seg + 1]
            seg = seg + 1
        else:
            y[0] = breaks[seg]
            seg = seg - 1
        kind = EV_FOLD_SEGMENT
    contact_after = 1 if (seg >= 0 and seg < contact.shape[0] and contact[seg] == 1) else 0
    if k_ev >= 3 and contact_after != contact_before:
        kind = EV_FOLD_BEGIN if contact_after == 1 else EV_FOLD_END
    d[0], d[1], d[2], d[3] = h1, h2, slide, seg
    return kind, m_before, mode_index(h1, h2, slide, contact_after)


@njit(cache=True, inline="always")
def _emit(exact, t0, tau, length, y, Q, L, slide, h1, h2, seg, m_m, ph0, f0, df,
          dt_out, k_next, n_out, out_t, out_y, out_disc, n_pc, pc_buf, yev):
    """Output samples (grid k dt_out) and Poincare points (phase = 2 pi n) inside the piece
    (tau, tau + length] of the solution: the exact one (exact = 1, coefficients L) or the
    Dormand-Prince interpolant from y (Q). Returns the updated (n_out, k_next, n_pc)."""
    t_abs0 = t0 + tau
    t_abs1 = t0 + tau + length
    while n_out < out_t.shape[0]:
        tk = k_next * dt_out
        if tk > t_abs1 + 1e-12 * max(1.0, abs(t_abs1)):
            break
        if tk >= t_abs0 - 1e-15:
            _state_at(exact, tk - t_abs0, length, y, Q, L, slide, m_m, yev)
            out_t[n_out] = tk
            for i in range(4):
                out_y[n_out, i] = yev[i]
            out_disc[n_out, 0] = h1
            out_disc[n_out, 1] = h2
            out_disc[n_out, 2] = slide
            out_disc[n_out, 3] = seg
            n_out += 1
        k_next += 1
    pa = _phase_at(tau, ph0, f0, df)
    pb = _phase_at(tau + length, ph0, f0, df)
    nper = math.floor(pa / (2.0 * math.pi)) + 1
    while nper * 2.0 * math.pi <= pb and n_pc < pc_buf.shape[0]:
        tp = _tau_of_phase(nper * 2.0 * math.pi, ph0, f0, df, tau, tau + length)
        _state_at(exact, tp - tau, length, y, Q, L, slide, m_m, yev)
        pc_buf[n_pc, 0] = t0 + tp
        for i in range(4):
            pc_buf[n_pc, 1 + i] = yev[i]
        pc_buf[n_pc, 5] = nper
        n_pc += 1
        nper += 1
    return n_out, k_next, n_pc


@njit(cache=True, inline="always")
def _state_at(exact, s, length, y, Q, L, slide, m_m, out):
    """State at local time s (clamped to [0, length]) of the current piece of solution."""
    if exact:
        _lin_eval(min(max(s, 0.0), length), L, slide, m_m, out)
    else:
        th = s / length if length > 0.0 else 1.0
        _dense(y, Q, length, min(max(th, 0.0), 1.0), out)
        if slide == 0:
            out[1] = 0.0


@njit(cache=True, inline="always")
def _switch(k_ev, t, y, d, P, breaks, coef, contact, ev_buf, n_ev):
    """apply_event, and its record in row n_ev of ev_buf (t, kind, state, mode before, mode after)."""
    kind, m_before, m_after = apply_event(k_ev, y, d, P, breaks, coef, contact)
    ev_buf[n_ev, 0] = t
    ev_buf[n_ev, 1] = kind
    for i in range(4):
        ev_buf[n_ev, 2 + i] = y[i]
    ev_buf[n_ev, 6] = m_before
    ev_buf[n_ev, 7] = m_after


@njit(cache=True, nogil=True)
def integrate_kernel(y, disc, t0, t1, A0, dA, ph0, f0, df, P, breaks, coef, contact,
                     rtol, atol, h_max, dt_out, k_next,
                     out_t, out_y, out_disc, ev_buf, pc_buf, counts, h_init, closed=True):
    """Integrate from model time t0 to t1 (excitation A0 + dA tau, phase ph0 + 2 pi (f0 tau + df tau^2 / 2),
    tau = t - t0) starting in state y with discrete state disc = (h1, h2, slide, seg).

    y and disc are updated in place. Output sample k (time k dt_out) for k >= k_next is written to
    out_t/out_y/out_disc while room lasts; events to ev_buf rows (t, kind, x_c, v_c, x_r, v_r,
    mode_before, mode_after); Poincare points (phase = 2 pi n) to pc_buf rows (t, x_c, v_c, x_r, v_r, n).
    counts = [n_out, n_ev, n_pc, k_next, steps, rejected] on return.
    Returns (status, t_reached, h_suggested).
    """
    # Work arrays are allocated here, once per call; the loop runs in _integrate, compiled without
    # numba's reference counting (_nrt=False): with it, the atomic increments and decrements of the
    # arrays' reference counts at every helper call and view took most of the time. Both release
    # the GIL (nogil): a node's executor thread runs while its simulation thread integrates.
    K = np.empty((7, 4))
    ynew = np.empty(4)
    tmp = np.empty(4)
    yev = np.empty(4)
    Q = np.empty((4, 4))
    dd = np.empty(4, dtype=np.int64)
    ymid = np.empty((3, 4))
    L = np.empty(N_LIN)
    ya = np.empty(4)
    dya = np.empty(4)
    dyb = np.empty(4)
    dyev = np.empty(4)
    return _integrate(y, disc, t0, t1, A0, dA, ph0, f0, df, P, breaks, coef, contact, rtol, atol, h_max,
                      dt_out, k_next, out_t, out_y, out_disc, ev_buf, pc_buf, counts, h_init, closed,
                      K, ynew, tmp, yev, Q, dd, ymid, L, ya, dya, dyb, dyev)


@njit(cache=True, _nrt=False, nogil=True)
def _integrate(y, disc, t0, t1, A0, dA, ph0, f0, df, P, breaks, coef, contact, rtol, atol, h_max,
               dt_out, k_next, out_t, out_y, out_disc, ev_buf, pc_buf, counts, h_init, closed,
               K, ynew, tmp, yev, Q, dd, ymid, L, ya, dya, dyb, dyev):
    """The loop of integrate_kernel (same arguments, then its work arrays); every helper it calls in
    the loop is inlined, so that no array reference count is touched."""
    h1, h2, slide, seg = disc[0], disc[1], disc[2], disc[3]
    need_k0 = False
    n_out, n_ev, n_pc = counts[0], counts[1], counts[2]
    steps, rejected = counts[4], counts[5]
    max_ev, max_pc = ev_buf.shape[0], pc_buf.shape[0]
    T = t1 - t0
    nb_all = breaks.shape[0]
    tau = 0.0
    h = h_init if h_init > 0.0 else min(h_max, 1e-5)
    zeno = 0
    status = ST_DONE
    _rhs(tau, y, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K[0])
    while tau < T:
        if n_ev >= max_ev - 8:
            status = ST_EVENTS_FULL
            break
        if n_pc >= max_pc - 2:
            status = ST_POINCARE_FULL
            break
        if closed and dA == 0.0 and df == 0.0 and (slide == 0 or _piece_is_zero(seg, coef)) and \
                _lin_setup(h1, h2, slide, P, A0, f0, _phase_at(tau, ph0, f0, df), y, L):
            # ---- exact solution up to the next event or the end of the call ----
            t_rem = T - tau
            dscan = math.pi / (6.0 * max(L[L_WD], L[L_OM]))
            if dscan > h_max:
                dscan = h_max
            ta = 0.0
            t_ev = -1.0
            k_ev = -1
            for i in range(4):
                ya[i] = y[i]
            _rhs(tau, ya, A0, 0.0, ph0, f0, 0.0, h1, h2, slide, seg, P, breaks, coef, dya)
            while ta < t_rem and t_ev < 0.0:
                tb = min(ta + dscan, t_rem)
                _lin_eval(tb, L, slide, P[P_MM], ynew)
                _rhs(tau + tb, ynew, A0, 0.0, ph0, f0, 0.0, h1, h2, slide, seg, P, breaks, coef, dyb)
                for k in range(5):
                    if k >= 3 and (slide == 0 or nb_all < 2 or (k == 3 and (slide < 0 or seg >= nb_all - 1)) or (k == 4 and (slide > 0 or seg < 0))):
                        continue
                    g_b = _event_value(k, ynew, h1, h2, slide, seg, P, breaks, coef)
                    g_a = _event_value(k, ya, h1, h2, slide, seg, P, breaks, coef)
                    if g_a > 0.0:
                        g_a = 0.0
                    hi_k = -1.0
                    if g_b > 0.0:
                        hi_k = tb
                    else:
                        # a maximum of g between the scan points may cross zero unseen: find it
                        r_a = _event_rate(k, ya, dya, h1, h2, slide, seg, P, breaks, coef)
                        r_b = _event_rate(k, ynew, dyb, h1, h2, slide, seg, P, breaks, coef)
                        if r_a > 0.0 and r_b < 0.0 and _hermite_may_cross(g_a, g_b, r_a, r_b, tb - ta):
                            t_m = _lin_extremum(k, ta, tb, r_a, r_b, L, slide, h1, h2, seg, P, breaks, coef,
                                                tau, A0, ph0, f0, yev, dyev)
                            _lin_eval(t_m, L, slide, P[P_MM], yev)
                            g_m = _event_value(k, yev, h1, h2, slide, seg, P, breaks, coef)
                            if g_m > 0.0:
                                hi_k = t_m
                                g_b = g_m
                    if hi_k > 0.0:
                        th = _lin_refine(k, ta, hi_k, g_a, g_b, L, slide, h1, h2, seg, P, breaks, coef, yev)
                        if t_ev < 0.0 or th < t_ev:
                            t_ev = th
                            k_ev = k
                ta = tb
                for i in range(4):
                    ya[i] = ynew[i]
                    dya[i] = dyb[i]
            seg_len = t_ev if t_ev >= 0.0 else t_rem
            # outputs and Poincare points inside (tau, tau + seg_len]
            n_out, k_next, n_pc = _emit(1, t0, tau, seg_len, y, Q, L, slide, h1, h2, seg, P[P_MM], ph0, f0, df,
                                        dt_out, k_next, n_out, out_t, out_y, out_disc, n_pc, pc_buf, yev)
            _lin_eval(seg_len, L, slide, P[P_MM], y)
            steps += 1
            need_k0 = True
            if k_ev < 0:
                tau = T
                break
            tau += seg_len
            zeno = zeno + 1 if seg_len < 1e-12 else 0
            if zeno > 100:
                status = ST_ZENO
                break
            dd[0], dd[1], dd[2], dd[3] = h1, h2, slide, seg
            _switch(k_ev, t0 + tau, y, dd, P, breaks, coef, contact, ev_buf, n_ev)
            h1, h2, slide, seg = dd[0], dd[1], dd[2], dd[3]
            n_ev += 1
            continue
        if need_k0:
            _rhs(tau, y, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K[0])
            need_k0 = False
        if h > h_max:
            h = h_max
        last = False
        if tau + h >= T:
            h = T - tau
            last = True
        if h < 1e-15 * max(1.0, abs(t0 + tau)):
            if last:
                tau = T
                break
            status = ST_STEP_TOO_SMALL
            break
        _step(tau, y, h, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K, ynew, tmp)
        err = 0.0
        for i in range(4):
            e = 0.0
            for s in range(7):
                e += _E[s] * K[s, i]
            sc = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
            err += (h * e / sc) ** 2
        err = math.sqrt(err / 4.0)
        if err > 1.0:
            rejected += 1
            h *= max(0.2, 0.9 * err ** -0.2)
            continue
        steps += 1
        # --- look for the earliest switching event inside the accepted step ---
        _dense_coeffs(K, Q)
        for q in range(3):
            _dense(y, Q, h, 0.25 * (q + 1), ymid[q])
        th_ev = 2.0
        k_ev = -1
        nb = breaks.shape[0]
        for k in range(5):
            # skip switching functions that cannot fire in this discrete state
            if k >= 3 and (slide == 0 or nb < 2 or (k == 3 and (slide < 0 or seg >= nb - 1)) or (k == 4 and (slide > 0 or seg < 0))):
                continue
            th_prev = 0.0
            for q in range(1, 5):
                th = 0.25 * q
                if th_prev >= th_ev:
                    break
                if q == 4:
                    g = _event_value(k, ynew, h1, h2, slide, seg, P, breaks, coef)
                else:
                    g = _event_value(k, ymid[q - 1], h1, h2, slide, seg, P, breaks, coef)
                if g > 0.0:
                    # bracket [th_prev, th]: bisection (robust, the interpolant is cheap)
                    lo, hi = th_prev, min(th, th_ev)
                    for _ in range(60):
                        mid = 0.5 * (lo + hi)
                        _dense(y, Q, h, mid, yev)
                        if _event_value(k, yev, h1, h2, slide, seg, P, breaks, coef) > 0.0:
                            hi = mid
                        else:
                            lo = mid
                        if hi - lo < 1e-14:
                            break
                    if hi < th_ev:
                        th_ev = hi
                        k_ev = k
                    break
                th_prev = th
        h_step = h
        if k_ev >= 0:
            h_step = th_ev * h
            # redo the step exactly to the event time (K[0] still holds f(tau, y))
            _step(tau, y, h_step, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K, ynew, tmp)
            _dense_coeffs(K, Q)
        # --- outputs inside (tau, tau + h_step] from the dense output of this (possibly shortened) step ---
        n_out, k_next, n_pc = _emit(0, t0, tau, h_step, y, Q, L, slide, h1, h2, seg, P[P_MM], ph0, f0, df,
                                    dt_out, k_next, n_out, out_t, out_y, out_disc, n_pc, pc_buf, yev)
        # advance
        tau += h_step
        for i in range(4):
            y[i] = ynew[i]
        if k_ev < 0:
            if last:
                tau = T
            for i in range(4):
                K[0, i] = K[6, i]
            h *= min(5.0, max(0.2, 0.9 * max(err, 1e-10) ** -0.2))
            zeno = 0
            continue
        # --- handle the event: switch the discrete state ---
        zeno = zeno + 1 if h_step < 1e-12 else 0
        if zeno > 100:
            status = ST_ZENO
            break
        dd[0], dd[1], dd[2], dd[3] = h1, h2, slide, seg
        _switch(k_ev, t0 + tau, y, dd, P, breaks, coef, contact, ev_buf, n_ev)
        h1, h2, slide, seg = dd[0], dd[1], dd[2], dd[3]
        n_ev += 1
        _rhs(tau, y, A0, dA, ph0, f0, df, h1, h2, slide, seg, P, breaks, coef, K[0])
    disc[0], disc[1], disc[2], disc[3] = h1, h2, slide, seg
    counts[0], counts[1], counts[2], counts[3] = n_out, n_ev, n_pc, k_next
    counts[4], counts[5] = steps, rejected
    return status, t0 + tau, h


@njit(cache=True, _nrt=False, nogil=True)
def sample_columns(t, y, disc, t0, A0, dA, f0, df, phase0, P, breaks, coef, contact, cols, mode, fold_contact):
    """The per-sample columns of a Segment, in one pass over the output samples (times t, states y,
    discrete states disc): rows of cols = x_c, v_c, x_r, v_r, amplitude, frequency, phase (wrapped
    to [0, 2 pi)), f_e, f_i, f_b, f_f; mode (Table 3) and fold_contact. Forces by the same equations
    as _rhs. The excitation is computed with numpy's operations in numpy's order (A0 + dA tau,
    phase0 + 2 pi (f0 tau + (df / 2) tau tau), np.mod), so every value is the one the
    former vectorised form gave, bit for bit."""
    hdf = 0.5 * df
    for n in range(t.shape[0]):
        tau = t[n] - t0
        amp = A0 + dA * tau
        ph = phase0 + TWO_PI * (f0 * tau + hdf * tau * tau)
        r = ph % TWO_PI          # Python's float rule, which is np.mod's: fmod, then into [0, 2 pi)
        h1, h2, slide, seg = disc[n, 0], disc[n, 1], disc[n, 2], disc[n, 3]
        for i in range(4):
            cols[i, n] = y[n, i]
        cols[4, n] = amp
        cols[5, n] = f0 + df * tau
        cols[6, n] = r
        f_e = amp * math.sin(ph)
        f_i = interaction_force(y[n, 2], y[n, 3], h1, h2, P)
        f_b = fold_force(y[n, 0], seg, breaks, coef)
        cols[7, n] = f_e
        cols[8, n] = f_i
        cols[9, n] = f_b
        cols[10, n] = friction_force(f_i + f_b, slide, P)
        c = 1 if (seg >= 0 and seg < contact.shape[0] and contact[seg] == 1) else 0
        fold_contact[n] = c == 1
        mode[n] = mode_index(h1, h2, slide, c)
