# drawn by ductpaint.plans.family.sample(n=40, seed=0); refused before the Step-6 re-tunes of issue 13
name: family-0-005
centreline:
  inlet_straight_m: 0.39
  bend_length_m: 2.148
  outlet_straight_m: 0.338
  offset_m: 0.412
inlet:
  diameter_m: 0.632
outlet:
  corners_m:
  - - 0.323
    - -0.304
  - - 0.309
    - 0.309
  - - -0.302
    - 0.292
  - - -0.326
    - -0.316
  corner_radii_m:
  - 0.223
  - 0.279
  - 0.227
  - 0.279
morph:
  start_m: 0.414
  end_m: 2.168
