# Family member "straight" (issue 13): no S-offset, a 0.8 m circle into a 0.72 m square with 0.25 m fillets,
# 3.0 m long. Same format as config/duct-s.yaml.
name: straight
centreline:
  inlet_straight_m: 0.15
  bend_length_m: 2.70
  outlet_straight_m: 0.15
  offset_m: 0.0
inlet:
  diameter_m: 0.80
outlet:
  corners_m: [[0.36, -0.36], [0.36, 0.36], [-0.36, 0.36], [-0.36, -0.36]]
  corner_radii_m: [0.25, 0.25, 0.25, 0.25]
morph:
  start_m: 0.30
  end_m: 2.70
