# drawn by ductpaint.plans.family.sample(n=40, seed=0); refused before the Step-6 re-tunes of issue 13
name: family-0-015
centreline:
  inlet_straight_m: 0.3
  bend_length_m: 1.274
  outlet_straight_m: 0.241
  offset_m: 0.0
inlet:
  diameter_m: 0.711
outlet:
  corners_m:
  - - 0.281
    - -0.359
  - - 0.28
    - 0.351
  - - -0.286
    - 0.348
  - - -0.275
    - -0.353
  corner_radii_m:
  - 0.174
  - 0.224
  - 0.201
  - 0.247
morph:
  start_m: 0.381
  end_m: 1.632
