"""The hybrid integrator: events on their surfaces, convergence, continuity, hand calculations."""
import math

import numpy as np
import pytest

from capsule_model import (FOLD_CASES, CapsuleParams, Model, ParameterError, advance, initial_state,
                               load_fold, simulate, velocity_psd)
from capsule_model import _kernel as K
from capsule_model.contact import table_to_ppoly, tabulate_resistance

CP = CapsuleParams()
MUG = CP.mu * CP.G


@pytest.fixture(scope="module")
def run45():
    model = Model.build(fold=load_fold("case3"))
    st, seg = simulate(model, 0.2, 45.0, 2.0, dt_out=1e-4)
    return model, seg


def test_events_lie_on_their_switching_surfaces(run45):
    model, seg = run45
    ev = seg.events
    k1 = ev[(ev["kind"] == K.EV_K1_BEGIN) | (ev["kind"] == K.EV_K1_END)]
    k2 = ev[(ev["kind"] == K.EV_K2_BEGIN) | (ev["kind"] == K.EV_K2_END)]
    assert len(k1) > 10 and len(k2) > 10
    np.testing.assert_allclose(k1["x_r"], CP.g1, atol=1e-11)
    np.testing.assert_allclose(k2["x_r"], -CP.g2, atol=1e-11)
    stick = ev[ev["kind"] == K.EV_STICK]
    assert np.all(stick["v_c"] == 0.0)
    slip = ev[(ev["kind"] == K.EV_SLIP_FWD) | (ev["kind"] == K.EV_SLIP_BWD)]
    assert len(slip) > 0
    # at break-away |F_i + F_b| = mu G (Eq. 18)
    f_net = np.array([K.interaction_force(e["x_r"], e["v_r"], 1 if e["x_r"] >= CP.g1 else 0,
                                          1 if e["x_r"] <= -CP.g2 else 0, model.P) for e in slip]) \
        + model.fold(slip["x_c"])
    np.testing.assert_allclose(np.abs(f_net), MUG, rtol=1e-6)
    # events are in time order and modes chain: each event starts in the mode the previous left
    assert np.all(np.diff(ev["t"]) >= 0)
    assert np.all(ev["mode_before"][1:] == ev["mode_after"][:-1])


def test_fold_contact_begins_at_g_b(run45):
    model, seg = run45
    fit = load_fold("case3")
    ev = seg.events
    begin = ev[ev["kind"] == K.EV_FOLD_BEGIN]
    assert len(begin) >= 1
    np.testing.assert_allclose(begin["x_c"], fit.g_b, atol=1e-11)


def test_samples_report_table3_modes_consistently(run45):
    model, seg = run45
    stuck = seg.mode % 6 // 2 == 0
    assert np.all(seg.v_c[stuck] == 0.0)
    fwd = seg.mode % 6 // 2 == 1
    assert np.all(seg.v_c[fwd] >= -1e-9)
    sigma = seg.mode // 6
    assert np.all(seg.x_r[sigma == 1] >= CP.g1 - 1e-9)
    # friction balances the other forces while stuck (Eq. 18, third case)
    np.testing.assert_allclose(seg.f_f[stuck], -(seg.f_i[stuck] + seg.f_b[stuck]), atol=1e-15)
    assert np.all(np.abs(seg.f_f[stuck]) <= MUG + 1e-12)


@pytest.mark.parametrize("A, f", [(0.1, 35.0), (0.012, 35.0), (0.135, 45.0)])
def test_closed_form_and_runge_kutta_agree(A, f):
    """Two independent solutions of the same equations: the exact solution in the linear modes and
    Dormand-Prince everywhere; same events, same trajectory to 1e-9 m over 1 s."""
    a = simulate(Model.build(closed_form=True), A, f, 1.0)[1]
    b = simulate(Model.build(closed_form=False, rtol=1e-12), A, f, 1.0)[1]
    assert len(a.events) == len(b.events)
    np.testing.assert_array_equal(a.events["kind"], b.events["kind"])
    # the very first event (x_r leaving the k2 boundary at t = 0+) is located to 2e-9 s either way
    np.testing.assert_allclose(a.events["t"], b.events["t"], rtol=0, atol=2e-9)
    np.testing.assert_allclose(a.x_c, b.x_c, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.x_r, b.x_r, rtol=0, atol=1e-9)


def test_tighter_tolerance_changes_x_c_at_1s_by_less_than_1e_9_m():
    a = Model.build(rtol=1e-10, closed_form=False)
    b = Model.build(rtol=1e-12, closed_form=False)
    xa = simulate(a, 0.1, 35.0, 1.0)[0].x_c
    xb = simulate(b, 0.1, 35.0, 1.0)[0].x_c
    assert abs(xa - xb) < 1e-9


def test_chunked_advance_matches_one_call():
    model = Model.build(fold=load_fold("case2"))
    st = initial_state(model)
    one_state, one = advance(model, st, 0.5, 0.2, 45.0)
    s = st
    parts = []
    for k in range(1, 51):
        s, seg = advance(model, s, k * 0.01, 0.2, 45.0)
        parts.append(seg)
    x = np.concatenate([p.x_c for p in parts])
    seq = np.concatenate([p.seq for p in parts])
    assert np.array_equal(seq, np.arange(len(one.t)))
    # chunk ends shorten a step, so the step sequences differ: agreement is to the integration
    # error (rtol 1e-10 on millimetres, grown over 0.5 s of impacts), not bit for bit
    np.testing.assert_allclose(x, one.x_c, rtol=0, atol=1e-8)


def test_frequency_change_keeps_force_continuous():
    """phase' = 2 pi f: a jump of f from 35 to 45 Hz leaves F_e = A sin(phase) continuous."""
    model = Model.build()
    st = initial_state(model)
    st, a = advance(model, st, 0.1037, 0.1, 35.0, dt_out=1e-5)
    st, b = advance(model, st, 0.2, 0.1, 45.0, dt_out=1e-5)
    fe = np.concatenate([a.f_e, b.f_e])
    # largest step between samples 10 us apart: A * 2 pi f * dt = 0.1 * 2 pi 45 * 1e-5 = 2.8e-4 N
    assert np.max(np.abs(np.diff(fe))) < 0.1 * 2 * math.pi * 45 * 1e-5 * 1.01
    assert np.all(np.diff(np.concatenate([a.t, b.t])) > 0)


def test_amplitude_ramp_is_linear_in_time():
    model = Model.build()
    st, seg = advance(model, initial_state(model), 0.1, 0.0, 40.0, amplitude_end=0.2)
    np.testing.assert_allclose(seg.amplitude, 2.0 * seg.t, atol=1e-15)


def test_capsule_sticks_when_force_below_mu_G():
    """Without impact springs and with slow forcing, F_i follows F_e (quasi-static: m_m w^2 << k),
    so A = 5 mN < mu G = 7.8 mN never breaks the shell away: x_c stays exactly 0."""
    model = Model.build(CapsuleParams(k1=0.0, k2=0.0))
    st, seg = simulate(model, 5e-3, 2.0, 2.0)
    assert np.all(seg.x_c == 0.0) and np.all(seg.v_c == 0.0)
    assert np.all(np.abs(seg.f_i) < MUG)
    assert not np.any(np.isin(seg.events["kind"], [K.EV_SLIP_FWD, K.EV_SLIP_BWD]))


def test_capsule_breaks_away_when_force_exceeds_mu_G():
    """Same setup at A = 10 mN > mu G: the shell slips when |F_i| first reaches mu G. While stuck
    the magnet is a linear oscillator m_m x'' + c x' + k x = A sin(w t); scipy's solve_ivp
    (an independent integrator) locates |k x + c x'| = mu G on it."""
    from scipy.integrate import solve_ivp

    cp = CapsuleParams(k1=0.0, k2=0.0)
    A, f = 10e-3, 2.0
    w = 2 * math.pi * f
    model = Model.build(cp)
    st, seg = simulate(model, A, f, 1.0)
    slips = seg.events[np.isin(seg.events["kind"], [K.EV_SLIP_FWD, K.EV_SLIP_BWD])]
    assert len(slips) > 0 and slips["kind"][0] == K.EV_SLIP_FWD

    def rhs(t, z):
        return [z[1], (A * math.sin(w * t) - cp.k * z[0] - cp.c * z[1]) / cp.m_m]

    def breakaway(t, z):
        return cp.k * z[0] + cp.c * z[1] - MUG
    breakaway.terminal = True
    ref = solve_ivp(rhs, (0, 1.0), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-15, events=breakaway)
    assert slips["t"][0] == pytest.approx(ref.t_events[0][0], abs=1e-7)
    assert slips["x_r"][0] == pytest.approx(ref.y_events[0][0][0], abs=1e-10)


def test_free_magnet_in_stuck_shell_is_a_damped_linear_oscillator():
    """Gaps wide enough that no impact happens, shell stuck: steady amplitude of x_r is
    A / sqrt((k - m_m w^2)^2 + (c w)^2) (hand formula for a driven damped oscillator)."""
    cp = CapsuleParams(g1=10e-3, g2=10e-3, mu=2.0)
    model = Model.build(cp)
    A, f = 2e-3, 20.0
    w = 2 * math.pi * f
    expected = A / math.hypot(cp.k - cp.m_m * w * w, cp.c * w)
    st, seg = simulate(model, A, f, 40.0, dt_out=1e-4)
    tail = seg.x_r[seg.t > 38.0]
    assert (tail.max() - tail.min()) / 2 == pytest.approx(expected, rel=1e-4)
    assert np.all(seg.x_c == 0.0)


def test_velocity_psd_peaks_at_driving_frequency():
    model = Model.build()
    st, seg = simulate(model, 0.012, 35.0, 8.0, dt_out=1e-4)
    f, p = velocity_psd(seg, t_from=3.0)
    assert f[np.argmax(p)] == pytest.approx(35.0, abs=1.0)


def test_tabulated_fx_and_fitted_fb_agree_on_crossing():
    """Fig. 12: integrating with F_x (Eq. 14, tabulated) or F_b (Eq. 15) gives the same crossing."""
    x, fx = tabulate_resistance(FOLD_CASES["case3"], CP, step=0.1e-3)
    fit = load_fold("case3")
    for A, crosses in ((0.19, False), (0.215, True)):
        times = []
        for fold in (table_to_ppoly(x, fx), fit):
            st, seg = simulate(Model.build(fold=fold), A, 45.0, 4.0, dt_out=1e-3)
            past = np.nonzero(seg.x_c > fit.far_end)[0]
            assert (len(past) > 0) is crosses
            times.append(seg.t[past[0]] if len(past) else None)
        if crosses:
            assert abs(times[0] - times[1]) < 0.01


@pytest.mark.parametrize("make, name", [
    (lambda: CapsuleParams(m_m=-1e-3), "m_m"),
    (lambda: CapsuleParams(k=0.0), "k"),
    (lambda: CapsuleParams(g1=0.5), "g1"),
    (lambda: simulate(Model.build(), float("nan"), 35.0, 0.1), "amplitude"),
    (lambda: simulate(Model.build(), 0.1, 5000.0, 0.1), "frequency"),
    (lambda: simulate(Model.build(), 0.1, -1.0, 0.1), "frequency"),
])
def test_bad_input_names_the_parameter_and_range(make, name):
    with pytest.raises(ParameterError) as err:
        make()
    assert err.value.name == name
    assert "allowed" in str(err.value) and name in str(err.value)


def test_no_zeno_chatter_at_fold_breakpoints():
    """A capsule sliding back off the fold right at g_b used to alternate fold-begin/fold-end at
    one instant (45 Hz, 182 mN, case 5, t = 2.19 s). The breakpoint ahead can only be crossed
    moving forward and the one behind only moving backward, and located states are put exactly
    on their surface: the run completes and every fold event moves the way it says."""
    model = Model.build(fold=load_fold("case5"))
    st, seg = simulate(model, 0.182, 45.0, 3.0, dt_out=1e-3)
    ev = seg.events
    fold_ev = ev[np.isin(ev["kind"], [K.EV_FOLD_BEGIN, K.EV_FOLD_END, K.EV_FOLD_SEGMENT])]
    assert len(fold_ev) > 0
    begin = ev[ev["kind"] == K.EV_FOLD_BEGIN]
    assert np.all(begin["v_c"] > 0)            # the fold (first piece) is entered moving forward
    np.testing.assert_array_equal(begin["x_c"], model.fold.breaks[0])


def test_no_zeno_chatter_when_velocity_and_force_limit_meet():
    """v_c reaching 0 exactly as |F_i + F_x| reaches mu G (48 Hz, 198 mN, Fig. 2 fold, t = 3.85 s)
    used to repeat 'reverse' forever; the shell now sticks there and breaks away if |F| rises."""
    from capsule_model import PAPER_FIG2_FIT
    model = Model.build(fold=PAPER_FIG2_FIT)
    st, seg = simulate(model, 0.198, 48.0, 4.5, dt_out=1e-3)
    ev = seg.events
    rev = ev[ev["kind"] == K.EV_REVERSE]
    # a reversal really reverses: the direction after differs from the one before
    before = (rev["mode_before"] % 6) // 2
    after = (rev["mode_after"] % 6) // 2
    assert np.all(before != after)
