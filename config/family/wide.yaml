# Family member "wide": a 0.95 m inlet into a 0.90 m x 0.80 m outlet, S-offset 0.30 m (the envelope's
# widest sections).
name: wide
centreline:
  inlet_straight_m: 0.15
  bend_length_m: 2.70
  outlet_straight_m: 0.15
  offset_m: 0.30
inlet:
  diameter_m: 0.95
outlet:
  corners_m: [[0.45, -0.40], [0.45, 0.40], [-0.45, 0.40], [-0.45, -0.40]]
  corner_radii_m: [0.28, 0.28, 0.28, 0.28]
morph:
  start_m: 0.30
  end_m: 2.70
