# Nonlinear tire surrogate (roadcalc_ros/core/models/surrogates/nonlinear.py): the 6-D surrogate of
# M. Burger, Multibody Syst. Dyn. 2013, eqs. 45-47, with a nonlinear vertical road spring.
# 6-vectors in the order [x, y, z, rx, ry, rz] (road axes), SI units.
#
#   eq. 45:  M qB'' = K_B (qR - qB) + D_B (vR - vB) + F_U
#            F_U = K_U (u - qB)                       in x, y, rx, ry, rz (linear)
#            F_U = phi(u_z - qB_z)                    in z:
#            phi(d) = k0 d (1 + c d) for d > 0,  0 for d <= 0  (lift-off: the road cannot pull)
#            k0 = k_road[2], c = nonlinear.progressive
#   eq. 46:  V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR   (load on the spindle, unchanged)
#
# All keys of `surrogate:` mean what they mean in config/surrogate.yaml (read its comments);
# the values are the same except in x, y (mass, k_body, d_body, k_road) and z (k_road, mass, hub_mass,
# d_body), fitted to the detailed tire of the virtual measurement (config/tire.yaml) as follows.
# x, y: the rolling tire has no static horizontal stiffness; with transient slip [Pacejka 2012,
# ch. 7] it is a spring k = C / sigma in series with a damper c = C / V (slip stiffness C,
# relaxation length sigma, speed V), i.e. damper-like below k / (2 pi c) ~ 18 Hz (x) and
# 6 Hz (y). At Fz = 3.95 kN and V = 50 km/h: x: C_kappa = pkx1 Fz = 9.9e4 N,
# k = 8.2e5 N/m, c = 7.1e3 N s/m; y: C_alpha = pky1 Fz0 sin(2 atan(Fz / (pky2 Fz0))) = 6.7e4 N,
# k = 1.9e5 N/m, c = 4.9e3 N s/m. The surrogate chain K_B || D_B - belt - K_U becomes that
# Maxwell element with K_U = k, D_B = c and a soft K_B = 2e4 N/m (zero dynamics of the
# inversion K_B / D_B = 2.8 / 4.1 1/s): |K| within 10 % of the tire's from 1 to 20 Hz
# (config/surrogate.yaml's springs: 2-8 times the tire's at 0.5-2 Hz, phase 0 instead of
# 80-88 deg, which leaves the car on the horizontal surrogate springs with an almost undamped
# 3.4 Hz mode in system AB). c scales with 1/V: these values are for ~50 km/h.
# The belt mass in x, y is an equivalent mass (the detailed tire has none there): between D_B and
# K_U it gives the chain a fast pole ~ -D_B / M. With 8 kg that pole (-750 1/s in x) sat at
# |lambda h| = 0.75 for system AB's RK4 at 1 ms, whose error on the 50-200 Hz content of the
# load was Theorem 2 on Fx 1.7e-3 (front wheels, shipped 10 s drive; the inversion is Radau IIA,
# 16 substeps). M = 16 kg (x) / 12 kg (y) puts it at |lambda h| = 0.22 / 0.31; D_B and K_U
# refitted with it (K_B fixed): |K| within 5.7 % (x) / 8.7 % (y) of the Maxwell element from 1 to
# 20 Hz (the 8 kg values: 7 % / 9.7 %). M~ stays the 8 kg of belt the vehicle model carries in
# its wheel: eq. 46's + M~ aR takes that much inertia off the wheel, and M~ = 16 kg left a
# wheel of unsprung mass x0.5 (17.5 kg, core/study/sweep.py) 1.5 kg: system AB diverged.
# Theorem 2 then 4.6e-4 (forces, Fx front; test/test_theorem2.py).
# Vertical spring, fitted to the detailed tire of the virtual measurement (config/tire.yaml:
# Fz = cz1 rho + cz2 rho^2, cz1 = 1.8e5 N/m, cz2 = 1.5e6 N/m^2): with K_B,z = 5e5 N/m in
# series, least squares over 1-9 kN of the relative force error gives k0 = 2.65e5 N/m,
# c = 33 /m (max. error 2.4 %). At 3.7 kN: d = 10.4 mm, tangent stiffness
# k0 (1 + 2 c d) = 4.47e5 N/m, in series with K_B: 2.36e5 N/m (the tire: 234 kN/m).
# Vertical belt mass and damper: the detailed tire is massless with radial damping
# dz = 150 N s/m, its dynamic stiffness k_t + i w dz. The surrogate's (road fixed) is
#   K(w) = Z_B (k_U - M w^2) / (Z_B + k_U - M w^2) + M~ w^2,   Z_B = K_B + i w D_B;
# with M = M~ the belt inertia not moving with the rim acts like a negative mass,
# ~ +0.75 M w^2: with the 8 kg of config/surrogate.yaml |K| is 17-27 % above the tire's at
# wheel hop (13 Hz) and the damping 0.5-0.6 of dz. With M = M~ = 1 kg and
# D_B = dz ((K_B + k_U) / k_U)^2 = 685 N s/m: |K| within 1-4 % of the tire's from 1 to
# 13 Hz (7 % at 20 Hz), damping within 5 % (tangent k_U at 3.3-3.9 kN). This is what makes
# the variants' Fz damage invariant (report of `roadcalc study`). Belt mode
# sqrt((K_B + k_U) / M) ~ 150 Hz, damped: stable for RK4 at 1 ms in system AB.
# The model: this file's `nonlinear:` block selects the nonlinear surrogate (an explicit
# top-level `model: nonlinear` says the same; roadcalc_ros/core/models/surrogates/__init__.py).
surrogate:
  #          x        y        z        rx       ry       rz
  mass:     [16.0,    12.0,    1.0,     0.35,    0.7,     0.35]     # M_j  [kg, kg m^2]; x, y, z: see above
  k_body:   [2.0e4,   2.0e4,   5.0e5,   3.0e4,   6.0e4,   2.0e4]    # K_B  [N/m, N m/rad]; x, y: above
  d_body:   [6970.0,  4543.0,  685.0,   20.0,    40.0,    15.0]     # D_B  [N s/m, N m s/rad]; x, y, z: above
  k_road:   [8.61e5,  2.31e5,  2.65e5,  2.0e4,   4.0e4,   1.5e4]    # K_U  [N/m, N m/rad]; z: k0
  hub_mass: [8.0,     8.0,     1.0,     0.35,    0.7,     0.35]     # M~_j [kg, kg m^2]; z: = M; x, y: above

nonlinear:
  progressive: 33.0   # c [1/m], >= 0 (default 0): tangent stiffness k0 (1 + 2 c d); 0 = linear
  lift_off: true      # radial lift-off (default true); false: odd spring k0 d (1 + c |d|)

# Optional per-wheel overrides of any key above (also progressive, lift_off), e.g.
# wheels:
#   rl: {progressive: 30.0}
wheels: {}
