# Family member "steep" (issue 13): S-offset 0.55 m over a 2.4 m bend, 0.85 m inlet, the reference's outlet.
name: steep
centreline:
  inlet_straight_m: 0.15
  bend_length_m: 2.40
  outlet_straight_m: 0.15
  offset_m: 0.55
inlet:
  diameter_m: 0.85
outlet:
  corners_m: [[0.385, -0.295], [0.365, 0.310], [-0.375, 0.300], [-0.370, -0.300]]
  corner_radii_m: [0.19, 0.22, 0.20, 0.24]
morph:
  start_m: 0.30
  end_m: 2.40
