# Family member "asymmetric": an irregular outlet quadrangle with four different corner radii, from the
# envelope's tightest (0.17 m) to its widest (0.30 m), S-offset 0.30 m.
name: asymmetric
centreline:
  inlet_straight_m: 0.15
  bend_length_m: 2.70
  outlet_straight_m: 0.15
  offset_m: 0.30
inlet:
  diameter_m: 0.80
outlet:
  corners_m: [[0.40, -0.27], [0.33, 0.34], [-0.39, 0.29], [-0.34, -0.33]]
  corner_radii_m: [0.17, 0.30, 0.21, 0.26]
morph:
  start_m: 0.20
  end_m: 2.80
