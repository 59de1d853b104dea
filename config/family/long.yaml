# Family member "long": 3.3 m along the inlet axis (the envelope's longest: the boom's reach), the
# reference's sections and S-offset.
name: long
centreline:
  inlet_straight_m: 0.30
  bend_length_m: 2.70
  outlet_straight_m: 0.30
  offset_m: 0.35
inlet:
  diameter_m: 0.80
outlet:
  corners_m: [[0.385, -0.295], [0.365, 0.310], [-0.375, 0.300], [-0.370, -0.300]]
  corner_radii_m: [0.19, 0.22, 0.20, 0.24]
morph:
  start_m: 0.40
  end_m: 3.00
