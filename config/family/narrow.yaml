# Family member "narrow" (issue 13): a 0.62 m inlet into a 0.58 m x 0.48 m outlet, S-offset 0.25 m.
name: narrow
centreline:
  inlet_straight_m: 0.15
  bend_length_m: 2.70
  outlet_straight_m: 0.15
  offset_m: 0.25
inlet:
  diameter_m: 0.62
outlet:
  corners_m: [[0.29, -0.24], [0.29, 0.24], [-0.29, 0.24], [-0.29, -0.24]]
  corner_radii_m: [0.18, 0.18, 0.18, 0.18]
morph:
  start_m: 0.30
  end_m: 2.70
