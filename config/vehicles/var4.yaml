# VehicleVar4 (issue 13): VehicleRef with the dampers 50 % harder (bump and rebound, both axles).
name: VehicleVar4
base: ref
axles:
  front:
    damper_compression: 1950.0  # N s/m (ref 1300 x 1.5)
    damper_rebound: 3900.0      # N s/m (ref 2600 x 1.5)
  rear:
    damper_compression: 1800.0  # N s/m (ref 1200 x 1.5)
    damper_rebound: 3600.0      # N s/m (ref 2400 x 1.5)
