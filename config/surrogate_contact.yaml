# Contact tire surrogate (roadcalc_ros/core/models/surrogates/contact.py), written by
# `roadcalc fit-surrogate` --speed 50 --vehicle ref: fitted to the
# detailed tire (core/tire.py) in virtual rig tests at the drive's operating point.
# SI units, angles in rad. Fit report (residual = relative RMS of the fitted
# surrogate against the tire over the test; parameter +- standard error):
#   operating point: V = 13.889 m/s, Fz = 3679 N
#   vertical static: residual Fz (radius law) 8.26e-16, tangent stiffness of the chain 7.15e-03
#       radius.c1 = 180000 +- 1.2e-10 (6.6e-16 rel.)
#       radius.c2 = 1.5e+06 +- 4.3e-09 (2.9e-15 rel.)
#       vertical.k_road = 233296 +- 5e+03 (2.1e-02 rel.)
#       vertical.progressive = 41.5382 +- 1.6 (3.9e-02 rel.)
#   vertical dynamic: residual |K| 1-20 Hz (max) 6.24e-02
#       vertical.d_body = 630.868 +- 1.5e+02 (2.4e-01 rel.)
#   rolling radius: residual r_e 1.73e-13
#       radius.breff = 7.72537 +- 1.6e-09 (2.0e-10 rel.)
#       radius.dreff = 0.293578 +- 1.6e-11 (5.4e-11 rel.)
#       radius.freff = 0.07 +- 1.5e-11 (2.1e-10 rel.)
#   longitudinal slip: residual Fx 7.36e-04, My 7.26e-04
#       longitudinal.kx[0] = 25.3578 +- 0.00075 (3.0e-05 rel.)
#       longitudinal.kx[1] = -4.65843 +- 0.0014 (2.9e-04 rel.)
#       longitudinal.kx[2] = 0.425665 +- 0.0046 (1.1e-02 rel.)
#       moments.rolling = 0.0032914 +- 4.1e-19 (1.2e-16 rel.)
#   lateral slip: residual Fy 3.56e-03, Mx 3.56e-03, Mz 5.26e-03
#       lateral.ky[0] = 17.5208 +- 0.049 (2.8e-03 rel.)
#       lateral.ky[1] = -6.81937 +- 0.09 (1.3e-02 rel.)
#       lateral.ky[2] = -0.798862 +- 0.3 (3.8e-01 rel.)
#       moments.trail = 0.0285417 +- 1.2e-09 (4.3e-08 rel.)
#       moments.trail_load = -0.101291 +- 1.2e-07 (1.2e-06 rel.)
#       moments.mx_fy = 0.0145311 +- 1.6e-18 (1.1e-16 rel.)
#   camber: residual Fy 7.45e-16, Mx 1.10e-15, Mz 6.65e-05
#       lateral.camber = 1 +- 1.1e-16 (1.1e-16 rel.)
#       moments.mx_camber = -0.1896 +- 2e-17 (1.0e-16 rel.)
#       moments.mz_camber = 0.0946513 +- 6.7e-07 (7.1e-06 rel.)
#   relaxation (lateral): residual Fy 1.35e-05
#       lateral.sigma = 0.349453 +- 1.9e-06 (5.3e-06 rel.)
#   relaxation (longitudinal): residual Fx 5.62e-05
#       longitudinal.sigma = 0.119707 +- 2.4e-06 (2.0e-05 rel.)
#   cleat (validation): residual slope max |s_x - tire| [rad] 5.21e-05, slope peak tire [rad] 8.33e-02, Fx peak tire [N] 4.60e+02
model: contact
contact:
  # vertical chain (nonlinear surrogate's): belt mass on sidewall K_B || D_B, road spring
  # phi(d) = k_road d (1 + progressive d), lift-off. k_road, progressive: vertical static
  # test (chain tangent stiffness vs the tire's over 0.4..1.7 Fz); d_body: vertical dynamic
  # (|K| 1..20 Hz). NOT identifiable from the massless tire: mass = hub_mass (1 kg: no belt
  # inertia in the tire; small keeps the belt mode ~150 Hz above the band) and k_body (only
  # its series combination with the road spring is seen; 5e5 N/m as config/surrogate.yaml).
  vertical:
    mass: 1
    k_body: 500000
    d_body: 630.86812
    k_road: 233295.63
    progressive: 41.538158
    lift_off: true
    hub_mass: 1
  # r0: the tire's unloaded radius; deflection law N = c1 rho + c2 rho^2 (vertical static);
  # effective rolling radius r_e(rho) = r0 - rho0 (dreff atan(breff rho/rho0) + freff
  # rho/rho0), rho0 = fz0/c1 (rolling-radius test: V/omega of free rolling); fz0 = the
  # drive's wheel load (the operating point).
  radius:
    r0: 0.316
    c1: 180000
    c2: 1500000
    fz0: 3678.75
    breff: 7.725375
    dreff: 0.29357798
    freff: 0.07
  # slip stiffness C_k(N) = N (kx0 + kx1 dN + kx2 dN^2), dN = (N - fz0)/fz0 [-]
  # (slip sweeps at 0.5..1.5 fz0); sigma: relaxation length [m] (slip-ratio step).
  longitudinal:
    kx: [25.357787, -4.6584288, 0.42566505]
    sigma: 0.11970706
  # cornering stiffness C_a(N) = N (ky0 + ky1 dN + ky2 dN^2) [1/rad] (slip-angle sweeps);
  # sigma [m] (slip-angle step); camber: camber thrust Fy = camber N gamma (camber sweep).
  lateral:
    ky: [17.520752, -6.8193685, -0.79886151]
    sigma: 0.34945255
    camber: 1
  # Mx = (r_l + mx_fy N/fz0) F_yc + mx_camber N gamma; My = -r_l F_xc - rolling N
  # tanh(omega/omega_eps); Mz = -trail (1 + trail_load dN) F_yc + mz_camber N gamma +
  # twist tau. twist [N m/rad] is NOT identifiable (the tire has no patch twist): it only
  # scales u_rz. omega_eps: the detailed tire's.
  moments:
    mx_fy: 0.014531063
    mx_camber: -0.1896
    rolling: 0.0032914039
    omega_eps: 0.5
    trail: 0.028541711
    trail_load: -0.10129059
    mz_camber: 0.094651303
    twist: 1000
  # filter T [s] of the road plane and twist: 2 ms, short against the measured band
  # (150 Hz), long enough against the 1 ms RK4 step of system AB (h/T = 0.5); load_floor
  # [N]: the force laws use max(N, load_floor) (invertible through a lift-off);
  # speed_floor [m/s] of the slip laws. Set, not fitted.
  road:
    filter: 0.002
    load_floor: 200
    speed_floor: 1
# Optional per-wheel overrides of any group above, e.g.
# wheels:
#   rl: {vertical: {d_body: 700.0}}
wheels: {}
