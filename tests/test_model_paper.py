"""The model against the paper's Section 3 and 4 claims (zero initial conditions)."""
import numpy as np
import pytest

from capsule_model import PAPER_FIG2_FIT, Model, classify, simulate

# (f [Hz], A [mN], expected label or None, expected direction or None), from Section 3's text.
SECTION3_CLAIMS = [
    (35, 5, "P-1-2-0", "backward"),
    (35, 12, "P-1-2-0", "backward"),
    (35, 20, "P-2-4-0", None),
    (35, 50, None, "backward"),
    (35, 100, None, "forward"),
    (35, 181, "P-3-6-2", "backward"),
    (35, 184, "P-3-6-2", "forward"),
    (45, 12, "P-2-3-0", None),
    (45, 135, "P-2-4-1", "forward"),
]


@pytest.fixture(scope="module")
def flat():
    return Model.build()


@pytest.mark.parametrize("f, a_mn, label, direction", SECTION3_CLAIMS)
def test_section3_motion_from_rest_matches_paper(flat, f, a_mn, label, direction):
    c = classify(flat, a_mn * 1e-3, f, transient=3.0, periods=100)
    if label is not None:
        assert c.label == label
    if direction is not None:
        assert c.direction == direction


@pytest.mark.parametrize("a_mn, crosses", [(209.5, True), (208.4, False)])
def test_section4_fold_crossing_at_45hz_with_fig2_fold(a_mn, crosses):
    """Fig. 10 (b), (c): with F_b from the Fig. 2 parameters, P1 = 209.5 mN crosses, P2 = 208.4 mN
    does not (the capsule ends up moving backward, away from the fold)."""
    model = Model.build(fold=PAPER_FIG2_FIT)
    st, seg = simulate(model, a_mn * 1e-3, 45.0, 15.0, dt_out=1e-3)
    crossed = bool(np.any(seg.x_c > PAPER_FIG2_FIT.far_end))
    assert crossed is crosses
    if not crosses:
        assert seg.x_c.max() < PAPER_FIG2_FIT.far_end
        assert st.x_c < PAPER_FIG2_FIT.g_b          # driven back off the fold
