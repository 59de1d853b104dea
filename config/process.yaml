# Process parameters of the painting task (ductpaint plan --process). Every key is optional; the defaults
# are the paper's experiment (W 23.1 cm, standoff 16 cm, plane speed 12.5 cm/s, flux 0.17 L/min, hoses 420°).
spray:
  width_m: 0.231            # spray pattern width W across the stroke (at the standoff)
  pattern_length_m: 0.06    # pattern length along the stroke (elliptical pattern)
  standoff_m: 0.16          # nozzle to wall along the spray axis
  flux_l_min: 0.17          # paint flux while the gun is on
  solids_fraction: 0.3      # volume fraction of solids (scales the absolute film only)
  tilt_max_deg: 5           # the spray axis may tilt this far off the wall normal, across the stroke, towards the
                            # centre of a ring's curvature within the wall (atan(standoff·κg/4)); 0: on the normal
speed:
  base_m_s: 0.125           # V0: sweep speed of the spray centre on a plane
  min_m_s: 0.05             # slower and the paint sags
  max_m_s: 0.20             # faster and the gun vibrates
  transition_m_s: 0.10      # nozzle speed on the gun-off moves (entry, transitions, exit)
  axis_rate_max_rad_s: null # a number: slow a whole ring, flux with it (same film), where the spray axis
                            # would turn faster than this at a tight corner; null: never
transfer_efficiency:        # η against the peripheral wall curvature (1/m, concave > 0); linear in between.
  curvature_per_m: [0.0, 2.5, 5.0, 10.0]   # PLACEHOLDER: replace by the cell's measured table
  efficiency: [0.60, 0.62, 0.645, 0.68]
interlacing:
  enabled: true             # false: pass B repaints pass A's rings (no interlacing), for comparison
  overlap_d: auto           # D / W; auto: the evenest pair, d ≈ 0.43 with B halfway between A's rings (film
                            # ±2 %; the paper's least-variance pair near d = 0.3, overlap_d 0.302 and
                            # interlacing_c 0.171, leaves ±3.7 % with 18 % fewer rings), or more overlap where the
                            # duct's rings keep their wall pitch too loosely for it (docs/planner1.md)
  interlacing_c: auto       # C / W; auto with overlap_d
rings:
  method: parallel-speed    # parallel-speed (default) | parallel | offset-speed | offset | normal | normal-speed
  hose_limit_deg: 420       # the hoses allow this much cumulative gun rotation about the duct axis
  samples_per_ring: 400     # task samples per ring (Planner II's IK wants about 400)
  entry_m: 0.5              # entry and exit run this far outside the duct along the centreline
coating:
  grid_m: 0.002             # unrolled wall grid spacing for the coating simulation
  edge_band_m: 0.12         # statistics leave out this band at each end, where the film tapers
  tolerance: 0.10           # in tolerance: within ±10 % of the design film
