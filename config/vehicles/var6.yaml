# VehicleVar6 (issue 13): VehicleRef with anti-roll bars 2.5 times stiffer (both axles).
name: VehicleVar6
base: ref
axles:
  front:
    antiroll_rate: 37500.0    # N/m per unit left-right travel difference (ref 15000 x 2.5)
  rear:
    antiroll_rate: 15000.0    # N/m (ref 6000 x 2.5)
