# Fold file: `folds:` is a list; each entry a preset name, {preset, x_b}, {x_b, h, w, E}
# (fitted from Eq. 1-14) or explicit F_b parameters of Eq. 15 (SI: m, N/m, N/m^2, N/m^3).
folds:
  - {g_b: 8.31e-3, l_b: 1.033e-3, m_b: 5.31e-3, g_l: 26.71e-3,
     beta: [-0.09111, 39.18e3, -19.25e6], eta: [0.6945, 2.183e3, 0.2106e6],
     source: "paper, caption of Fig. 2, written out as a custom fold"}
  - {x_b: 0.060, h: 1.8e-3, w: 1.6e-3, E: 20.0e3}
