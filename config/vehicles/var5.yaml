# VehicleVar5 (issue 13): VehicleRef with 25 % more unsprung mass (e.g. heavier wheels and brakes);
# the carrier inertias scale alike. Wheel hop ~12.4 Hz -> ~11 Hz.
name: VehicleVar5
base: ref
axles:
  front:
    unsprung_mass: 50.0               # kg (ref 40 x 1.25)
    carrier_inertia: [1.5, 0.625, 1.5]  # kg m^2 (ref x 1.25)
  rear:
    unsprung_mass: 43.75              # kg (ref 35 x 1.25)
    carrier_inertia: [1.375, 0.5625, 1.375]
