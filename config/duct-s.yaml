# The reference duct: an S-shaped inlet duct about 3 m long, a 0.8 m circle at the inlet morphing into a
# rounded irregular quadrangle of about 0.75 m x 0.6 m at the outlet, the outlet axis 0.35 m above the inlet's.
# World frame: the inlet centre is the origin, the inlet axis is +x, the S-offset is along +z (up).
# Section coordinates (u, v): u "right" (along the frame's b = -y), v "up" (along n); the centreline at (0, 0).
name: duct-s
centreline:
  inlet_straight_m: 0.15   # straight run before the S (x)
  bend_length_m: 2.70      # the S-bend spans this much along x: z(x) = offset * quintic smoothstep
  outlet_straight_m: 0.15  # straight run after the S (x)
  offset_m: 0.35           # outlet axis height above the inlet axis
inlet:
  diameter_m: 0.80
outlet:
  # corners going round the section (counter-clockwise looking downstream): right-bottom, right-top,
  # left-top, left-bottom; each with its own fillet radius (must exceed the gun standoff / 0.95)
  corners_m: [[0.385, -0.295], [0.365, 0.310], [-0.375, 0.300], [-0.370, -0.300]]
  corner_radii_m: [0.19, 0.22, 0.20, 0.24]
morph:                     # where the section changes from the circle to the quadrangle (arc length)
  start_m: 0.30
  end_m: 2.70
