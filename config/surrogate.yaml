# Tire surrogate (system B), M. Burger, Multibody Syst. Dyn. 2013, eqs. 45-47.
# Per wheel, diagonal per DoF, 6-vectors in the order [x, y, z, rx, ry, rz]
# (road axes; ry includes the wheel's spin angle). SI units.
#
#   eq. 45:  M qB'' = K_B (qR - qB) + D_B (vR - vB) - K_U (qB - u)
#   eq. 46:  V      = -K_B (qR - qB) - D_B (vR - vB) + M~ aR     (load on the spindle)
#   eq. 47:  0      = V - v_REF
#
# Where the numbers come from (engineering estimates for a 205/55 R16 class
# passenger-car tire, not fitted to a particular tire; the paper leaves them to
# "experience, heuristics ... or a more detailed tire model"):
# - The surrogate body is the tire belt/ring of a rigid-ring model (SWIFT-type):
#   belt mass ~ 8 kg; a thin ring of radius r ~ 0.3 m has m r^2 ~ 0.7 kg m^2
#   about the spin axis (ry) and half of that about x and z.
# - Vertical (z) fitted to the detailed tire of the virtual measurements (config/tire.yaml,
#   massless, radial damping dz = 150 N s/m, tangent stiffness 234 kN/m at 3.7 kN): with
#   M = M~ the belt inertia acts like a negative mass (~ +0.75 M w^2 in the dynamic
#   stiffness), so 8 kg made the surrogate 17-27 % stiffer than the tire at wheel hop (13 Hz)
#   and the variants' Fz damage less invariant (`roadcalc study`, invariance-study note).
#   M = M~ = 1 kg, K_U = 4.4e5 N/m (in series with K_B = 5e5: 234 kN/m, the tire's tangent
#   stiffness at the static load), D_B = dz ((K_B + K_U) / K_U)^2 ~ 685 N s/m: |K| within a
#   few per cent of the tire's from 1 to 13 Hz (config/surrogate_nl.yaml has the derivation).
# - K_B is the sidewall (rim <-> belt) stiffness, K_U the tread/contact
#   (belt <-> road) stiffness. In series they give the static tire stiffnesses:
#   vertical 5e5 * 4.4e5 / (5e5 + 4.4e5) = 2.34e5 N/m (typical 2-3e5 N/m),
#   longitudinal 5e5 * 3e5 / 8e5 ~ 1.9e5 N/m, lateral 3e5 * 2e5 / 5e5 = 1.2e5 N/m.
# - D_B (x, y, rotations) gives some 7-8 % of critical damping of the belt modes (40-60 Hz):
#   d ~ 2 * 0.075 * sqrt((K_B + K_U) * M), rounded. D_B > 0 is required: without it
#   the inversion DAE has index 3 instead of 2.
# - M~ (hub_mass): the belt mass that the vehicle model already carries in its
#   wheel mass; eq. 46's + M~ aR removes it from the load on the spindle so that
#   it is not counted twice. Set it to 0 if the vehicle model's wheel excludes the
#   tire belt.
# The model: without a top-level `model:` key the paper's diagonal surrogate (`model: diagonal`);
# `model: nonlinear` (config/surrogate_nl.yaml) or any registered model reads its own blocks.
surrogate:
  #          x        y        z        rx       ry       rz
  mass:     [8.0,     8.0,     1.0,     0.35,    0.7,     0.35]     # M_j  [kg, kg m^2]
  k_body:   [5.0e5,   3.0e5,   5.0e5,   3.0e4,   6.0e4,   2.0e4]    # K_B  [N/m, N m/rad]
  d_body:   [400.0,   300.0,   685.0,   20.0,    40.0,    15.0]     # D_B  [N s/m, N m s/rad]
  k_road:   [3.0e5,   2.0e5,   4.4e5,   2.0e4,   4.0e4,   1.5e4]    # K_U  [N/m, N m/rad]
  hub_mass: [8.0,     8.0,     1.0,     0.35,    0.7,     0.35]     # M~_j [kg, kg m^2]

# Optional per-wheel overrides of any key above, e.g.
# wheels:
#   rl: {k_body: [5.0e5, 3.0e5, 5.5e5, 3.0e4, 6.0e4, 2.0e4]}
wheels: {}
