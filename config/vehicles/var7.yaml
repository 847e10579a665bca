# VehicleVar7 (issue 13): VehicleRef with the CG 0.15 m further back: wheel-load distribution
# 50/50 instead of 56/44 (front/rear). Spring preloads carry the new static axle loads
# (front 1350*9.81*1.36/(2*2.70), rear 1350*9.81*1.34/(2*2.70)), so the car stands level.
name: VehicleVar7
base: ref
chassis:
  cg_to_front_axle: 1.34      # m (ref 1.19)
axles:
  front:
    spring_preload: 3335.4    # N
  rear:
    spring_preload: 3286.3    # N
