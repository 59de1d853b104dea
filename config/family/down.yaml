# Family member "down" (issue 13): the S goes down (offset -0.30 m), 0.75 m inlet, the reference's outlet.
name: down
centreline:
  inlet_straight_m: 0.15
  bend_length_m: 2.70
  outlet_straight_m: 0.15
  offset_m: -0.30
inlet:
  diameter_m: 0.75
outlet:
  corners_m: [[0.385, -0.295], [0.365, 0.310], [-0.375, 0.300], [-0.370, -0.300]]
  corner_radii_m: [0.19, 0.22, 0.20, 0.24]
morph:
  start_m: 0.30
  end_m: 2.70
