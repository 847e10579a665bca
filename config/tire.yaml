# Detailed tire for the virtual measurement (roadcalc_ros/core/models/tire.py, DetailedTire).
# A passenger-car tire 205/55 R16 (about 91 V), nominal load 4000 N, pressure ~2.2 bar.
# The tire is NOT a fitted data set: coefficients are representative values in the ranges of
#  [P] H.B. Pacejka, Tire and Vehicle Dynamics, 3rd ed., Butterworth-Heinemann 2012:
#      Magic Formula (ch. 4, MF notation p.., q.., r..), transient slip with relaxation length
#      (ch. 7, first-order transient slip "sigma d(alpha')/dt + |Vx| alpha' = -Vsy"),
#      effective rolling radius (MF 6.1 defaults BREFF 8.4, DREFF 0.27, FREFF 0.07),
#      rolling resistance qsy1 ~ 0.01,
#      its reference car tire (205/60 R15, FNOMIN 4000 N) taken as the pattern for a 205/55 R16.
#  [S] A.J.C. Schmeitz, A semi-empirical three-dimensional model of the pneumatic tyre rolling
#      over arbitrarily uneven road surfaces, PhD thesis TU Delft 2004 (tandem elliptical cams).
# Units SI; angles in rad. Keys of a group may also be given flat (without the group).
tire:
  geometry:
    r0: 0.316          # unloaded radius [m]: 16 in rim / 2 + 0.55 * 205 mm = 0.316
    width: 0.205       # section width [m]
  vertical:
    fz0: 4000.0        # nominal load FNOMIN [N] (as the reference car tire of [P])
    cz1: 1.8e+5        # linear radial stiffness [N/m]
    cz2: 1.5e+6        # progressive (quadratic) radial stiffness [N/m^2]: Fz = cz1 rho + cz2 rho^2
                       # -> at 3700 N: deflection 17.9 mm, tangent stiffness 234 kN/m (typical
                       #    200-250 kN/m of a car tire, Mitschke & Wallentowitz 2014)
    dz: 150.0          # radial damping [N s/m] (a few 100 N s/m at most for a car tire)
  enveloping:
    mode: tandem       # 'tandem' (two elliptical cams [S]) or 'point' (single contact point)
    cam_a: 0.33        # cam half length a_e [m] (~ R0; order of the values in [S])
    cam_b: 0.30        # cam half height b_e [m] (~ R0)
    cam_c: 1.8         # cam exponent c_e [-] (2 = ellipse; < 2 flatter flanks)
    tandem_base: 0.12  # distance l_f of the two cams [m] (of the order of the contact length)
    cam_reach: 0.16    # road sampled within +-cam_reach of each cam centre [m]
    cam_step: 0.0025   # road sampling step under a cam [m]
  rolling_radius:
    breff: 8.4         # MF 6.1 effective rolling radius parameters [P]
    dreff: 0.27
    freff: 0.07
  longitudinal:        # pure slip Fx0 = D sin(C atan(B k - E (B k - atan(B k)))), [P §4.3]
    pcx1: 1.65         # shape factor C [-]
    pdx1: 1.15         # peak friction mu_x at Fz0 [-]
    pdx2: -0.08        # variation of mu_x with dfz = (Fz - Fz0)/Fz0
    pex1: 0.3          # curvature E at Fz0 [-] (< 1)
    pex2: 0.0          # variation of E with dfz
    pkx1: 25.0         # slip stiffness Kx/Fz at Fz0 [-]
    pkx2: 0.0          # variation of Kx/Fz with dfz
    pkx3: -0.2         # exponent of the Kx variation with dfz
  lateral:             # Fy0 = D sin(C atan(B a - E (B a - atan(B a)))) + Fz pvy3 gamma
    pcy1: 1.3          # shape factor C [-]
    pdy1: 1.0          # peak friction mu_y at Fz0 [-]
    pdy2: -0.08        # variation with dfz
    pey1: -0.5         # curvature E [-]
    pky1: 20.0         # Ky max / Fz0 [1/rad]: Ky = pky1 Fz0 sin(2 atan(Fz/(pky2 Fz0)))
    pky2: 1.8          # load at max Ky / Fz0 [-]
    pvy3: 1.0          # camber thrust Fz pvy3 gamma [1/rad]; gamma > 0: top leans to +y
  aligning:            # Mz = -t(a) Fy0 + Mzr
    qdz1: 0.09         # pneumatic trail at a = 0 and Fz0, / R0 [-]  (t0 ~ 2.8 cm)
    qdz2: -0.01        # variation with dfz
    qbz1: 10.0         # trail decay B_t [1/rad]
    qcz1: 1.2          # trail shape C_t [-]
    qdz8: 0.3          # residual camber moment Fz R0 qdz8 gamma [-]
  combined:            # weighting functions G = cos(C atan(B x)) [P §4.3, simplified]
    rbx1: 12.0         # Fx reduction by slip angle: B = rbx1 cos(atan(rbx2 kappa))
    rbx2: 10.0
    rcx1: 1.0
    rby1: 10.0         # Fy reduction by slip ratio: B = rby1 cos(atan(rby2 alpha))
    rby2: 10.0
    rcy1: 1.05
  rolling:
    qsy1: 0.010        # rolling resistance moment My = -R0 Fz (qsy1 + qsy3 |Vx|/V0) [-]
    qsy3: 0.0005       # speed-dependent part [-]
    v0: 16.7           # reference speed LONGVL [m/s]
    omega_eps: 0.5     # spin rate [rad/s] below which My fades out smoothly (tanh)
  overturning:
    qsx1: 0.0          # Mx = R0 Fz (qsx1 - qsx2 gamma + qsx3 Fy/Fz0) [-]
    qsx2: 0.6
    qsx3: 0.05
  relaxation:
    sigma_kappa: 0.12  # longitudinal relaxation length [m] (~ Kx / c_cx [P ch. 7])
    sigma_alpha: 0.35  # lateral relaxation length [m] (~ 1 - 1.2 R0 at Fz0 [P ch. 7])
