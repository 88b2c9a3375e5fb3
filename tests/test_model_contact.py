"""Contact model, Eq. (1)-(15): penetration, F_x, and the F_b fit against the paper's Fig. 2."""
import numpy as np
import pytest

from capsule_model import FOLD_CASES, PAPER_FIG2_FIT, CapsuleParams, fit_fold_force, fold_force_b
from capsule_model.contact import (fit_to_ppoly, horizontal_resistance, penetration, reaction_forces,
                                       tabulate_resistance)
from capsule_model.presets import load_fold

CP = CapsuleParams()


def test_penetration_carries_the_capsule_weight():
    """Eq. (13): F_y(delta_max) = G = (1.8 g + 1.67 g) 9.81 m/s^2 = 34.04 mN."""
    assert CP.G == pytest.approx(3.47e-3 * 9.81, rel=1e-12)
    d = penetration(0.0, CP, None)
    fy, fx = reaction_forces(0.0, d, CP, None)
    assert fy == pytest.approx(CP.G, rel=1e-9)
    assert 0.05e-3 < d < 0.2e-3           # a tenth of a millimetre into a 0.69 mm wall


def test_flat_substrate_exerts_no_horizontal_force():
    """Head and tail hemispheres press symmetrically: F_x = 0 (to round-off) with no fold."""
    for x_c in (0.0, 3e-3, 20e-3):
        assert abs(horizontal_resistance(x_c, CP, None)) < 1e-15


@pytest.fixture(scope="module")
def case3_table():
    return tabulate_resistance(FOLD_CASES["case3"], CP, step=0.05e-3)


def test_case3_resistance_resists_climb_and_pushes_descent(case3_table):
    x, fx = case3_table
    climb = (x > 8.5e-3) & (x < 13e-3)
    descent = (x > 27.5e-3) & (x < 31.5e-3)
    assert np.all(fx[climb] < 0) and np.all(fx[descent] > 0)
    # Fig. 2: peak resistance about 20 mN shortly after contact (paper's fit: 20.5 mN at 9.34 mm)
    assert -fx.min() == pytest.approx(20.5e-3, rel=0.05)
    assert x[np.argmin(fx)] == pytest.approx(PAPER_FIG2_FIT.g_b + PAPER_FIG2_FIT.l_b, abs=0.3e-3)


def test_case3_fit_is_close_to_fig2_parameters(case3_table):
    """Our Eq. (15) fit of our Eq. (14) against the numbers printed under Fig. 2."""
    x, fx = case3_table
    fit = fit_fold_force(x, fx)
    for name in ("g_b", "m_b", "g_l"):
        assert getattr(fit, name) == pytest.approx(getattr(PAPER_FIG2_FIT, name), abs=0.15e-3), name
    assert fit.rms_error < 0.01 * -fx.min()          # the fit is within 1 % of peak (rms)
    # the paper's curve and ours differ by less than 15 % of peak anywhere
    assert np.max(np.abs(fold_force_b(x, PAPER_FIG2_FIT) - fx)) < 0.15 * -fx.min()


def test_fold_force_b_is_eq15_piece_by_piece():
    """Eq. (15) of the paper, written out here by hand at one point inside each piece."""
    for fit in (PAPER_FIG2_FIT, load_fold("case5")):
        (b0, b1, b2), (e0, e1, e2) = fit.beta, fit.eta
        g_b, l_b, m_b, g_l = fit.g_b, fit.l_b, fit.m_b, fit.g_l
        x1, x2 = g_b + 0.5 * l_b, g_b + 0.5 * (l_b + m_b)
        x3, x4 = g_l + 0.5 * (m_b - l_b), g_l + m_b - 0.5 * l_b
        s1, s2, s3, s4 = x1 - g_b, x2 - (g_b + m_b), x3 - g_l, x4 - (g_l + m_b)
        expect = [-(b0 * s1 + b1 * s1**2 + b2 * s1**3), -(e0 * s2 + e1 * s2**2 + e2 * s2**3),
                  -e0 * s3 + e1 * s3**2 - e2 * s3**3, -b0 * s4 + b1 * s4**2 - b2 * s4**3]
        top = 0.5 * (g_b + m_b + g_l)
        x = np.array([x1, x2, x3, x4, top, g_b - 1e-4, g_l + m_b + 1e-4])
        np.testing.assert_allclose(fold_force_b(x, fit), expect + [0.0, 0.0, 0.0], rtol=1e-9, atol=1e-15)
        assert fit_to_ppoly(fit).contact.all()


def test_fig2_fit_is_continuous_at_lb():
    """F_b1(g_b + l_b) = F_b2(g_b + l_b) = 20.5 mN in the paper's parameters (hand computed)."""
    g = PAPER_FIG2_FIT
    left = fold_force_b(g.g_b + g.l_b - 1e-12, g)
    right = fold_force_b(g.g_b + g.l_b + 1e-12, g)
    assert left == pytest.approx(-20.49e-3, abs=0.02e-3)
    assert right == pytest.approx(left, abs=0.02e-3)


def test_presets_file_has_all_table2_folds():
    for case in ("case2", "case3", "case4", "case5"):
        f = load_fold(case)
        assert f.rms_error < 0.5e-3
    assert load_fold("case1") is None and load_fold("none") is None
    # Larger fold (case 4/5, h = 2.347 mm) is touched earlier than the 1.6 mm ones
    assert load_fold("case5").g_b < load_fold("case3").g_b


def test_presets_are_refitted_when_the_tissue_changes():
    """A stiffer substrate or fold changes F_b: the preset is refitted from Eq. 1-14, not reused."""
    from capsule_model.presets import preset_fold
    nominal = load_fold("case3")
    assert preset_fold("case3", CapsuleParams()) == nominal
    stiff = preset_fold("case3", CapsuleParams(E=12e3), stiffness_scale=1.2)
    soft = preset_fold("case3", CapsuleParams(E=8e3), stiffness_scale=0.8)
    x = np.linspace(8e-3, 14e-3, 301)
    peak = {k: -fold_force_b(x, f).min() for k, f in (("stiff", stiff), ("nominal", nominal), ("soft", soft))}
    assert peak["soft"] < peak["nominal"] < peak["stiff"]
    # a stiffer tissue carries the capsule higher: penetration is shallower, contact starts later
    assert stiff.g_b >= nominal.g_b - 1e-4
