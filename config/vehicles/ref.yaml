# VehicleRef: system A of Burger (2013) §3.2 - mid-size passenger car (~1500 kg) up to the
# spindles, without tires.  Units SI.  Read by roadcalc_ros.io (overlays) and validated by
# roadcalc_ros.core.models.vehicle_params.VehicleParams.from_dict.
#
# The values are typical textbook magnitudes for a mid-size sedan, not data of a real car.
# Where they come from (ranges as discussed in):
#   [G] Gillespie, Fundamentals of Vehicle Dynamics, SAE 1992, ch. 5-6: body ride frequencies
#       about 1-1.5 Hz with the rear somewhat above the front, suspension damping ratio about
#       0.2-0.4, rebound damping larger than bump damping, weight distribution ~55-60 % front.
#   [R] Rill, Road Vehicle Dynamics, CRC 2012: mass and inertia magnitudes of passenger cars,
#       suspension and bushing (compliance) modelling.
#   [MW] Mitschke & Wallentowitz, Dynamik der Kraftfahrzeuge, Springer 2014: unsprung masses of
#       some 35-45 kg per wheel, radial tire stiffness ~200-250 kN/m, wheel hop ~10-15 Hz.
#   [A] assumed (engineering judgement, no specific source): bushing rates, stop clearances and
#       stop characteristics, carrier inertias, anti-roll bar rates, driver gains.
# Derived: spring wheel rate k_s from the chosen ride frequency f with a 220 kN/m tire,
#   k_ride = m_corner (2 pi f)^2, k_s = k_ride k_t / (k_t - k_ride); front f = 1.2 Hz,
#   rear 1.35 Hz [G].  Preload = sprung corner load m_s g (b or a) / (2 L), so the design
#   position is the static equilibrium.
name: VehicleRef
gravity: 9.81                 # m/s^2
chassis:
  mass: 1350.0                # kg, sprung mass (total vehicle 1500 kg with 4 unsprung) [R]
  inertia: [500.0, 2200.0, 2400.0]   # kg m^2, Ixx (roll), Iyy (pitch), Izz (yaw) about CG [R]
  cg_height: 0.55             # m, CG over the road at design position [R]
  cg_to_front_axle: 1.19      # m, a (56 % of the sprung weight on the front axle) [G]
  wheelbase: 2.70             # m, L [R]
aero:
  drag_area: 0.70             # m^2, c_w A = 0.30 x 2.3 m^2 (typical sedan) [MW]
  air_density: 1.20           # kg/m^3
axles:
  front:
    track: 1.56               # m [R]
    unsprung_mass: 40.0       # kg per wheel (carrier, brake, wheel, tire) [MW]
    carrier_inertia: [1.2, 0.5, 1.2]  # kg m^2, carrier + wheel non-spin part, [Ixx, Iyy, Izz] [A]
    wheel_spin_inertia: 1.0   # kg m^2, wheel + tire about the spin axis [R]
    wheel_radius: 0.31        # m, wheel-centre height at design position (205/55 R16) [R]
    spring_rate: 24000.0      # N/m, wheel rate (1.2 Hz ride, see header) [G]
    spring_preload: 3703.3    # N, 1350*9.81*1.51/(2*2.70)
    damper_compression: 1300.0  # N s/m, bump (zeta ~ 0.23 of the 5.7 kN s/m critical) [G]
    damper_rebound: 2600.0    # N s/m, rebound = 2x bump [G]
    bump_stop_clearance: 0.070    # m [A]
    rebound_stop_clearance: 0.090 # m [A]
    stop_linear: 5.0e+4        # N/m, progressive stop F = k1 s + k3 s^3 [A]
    stop_cubic: 5.0e+7         # N/m^3
    antiroll_rate: 15000.0    # N/m per unit left-right travel difference [A]
    bushing_stiffness: [5.0e+5, 5.0e+6, 1.0e+5, 5.0e+4, 5.0e+4]  # x N/m, y N/m, rx/ry/rz N m/rad [A]
    bushing_damping: [2000.0, 5000.0, 150.0, 100.0, 100.0]  # N s/m, N s/m, N m s/rad x3 [A]
  rear:
    track: 1.55
    unsprung_mass: 35.0
    carrier_inertia: [1.1, 0.45, 1.1]
    wheel_spin_inertia: 1.0
    wheel_radius: 0.31
    spring_rate: 23000.0      # N/m (1.35 Hz ride) [G]
    spring_preload: 2918.4    # N, 1350*9.81*1.19/(2*2.70)
    damper_compression: 1200.0
    damper_rebound: 2400.0
    bump_stop_clearance: 0.080
    rebound_stop_clearance: 0.090
    stop_linear: 5.0e+4
    stop_cubic: 5.0e+7
    antiroll_rate: 6000.0
    bushing_stiffness: [5.0e+5, 5.0e+6, 1.0e+5, 5.0e+4, 5.0e+4]
    bushing_damping: [2000.0, 5000.0, 150.0, 100.0, 100.0]
driver:                       # PI on chassis forward speed -> total rear drive torque [N m] [A]
  kp: 800.0                   # N m per m/s
  ki: 200.0                   # N m per m
  torque_limit: 2000.0        # N m (about 4.5 m/s^2 with a 0.31 m wheel)
