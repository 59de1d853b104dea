# The reference cell: the 10-DOF duct-painting arm (3 prismatic boom stages, 7 revolute joints) and the
# spray-gun I/O node on one CAN bus. SI units (m, rad, s, L/min); counts only for the drives' encoders.
# Simulated runs (`ductpaint demo`, `ductpaint run --sim`) use this file with the bus replaced by python-can's
# virtual interface; everything else stays as here.
name: cell1
period_s: 0.004
# the job's update failing this many cycles in a row (the cycle holds the last setpoints, gun closed)
# disables the drives; 1 to 1 s of cycles
update_failure_cycles: 50
bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000
  load_budget: 0.7
  frame_sharing: false
heartbeat:
  master_node_id: 0x7F
  master_period_s: 0.1
  node_period_s: 0.1
  consumer_timeout_s: 0.3
joints:
  # optional per joint: sign (1), offset_counts (0), eds (the drive shipped with ductpaint) and
  # quick_stop_option, the CiA 402 quick stop option code 0x605A written at boot (default 2):
  #   1 / 2 / 3 / 4: slow down on the slow-down ramp / quick-stop ramp / current limit / voltage limit, then
  #                  switch on disabled
  #   5 / 6 / 7 / 8: the same, then stay in quick stop active (the drive holds the axis at rest)
  # 0 (disable the drive function: the axis coasts) and manufacturer codes are refused
  # identity (optional): what `ductpaint bus scan` expects in the drive's 0x1018, each key optional:
  #   identity: {vendor_id: 0x00000DC7, product_code: 0x00000402, revision_min: 0x00010000}
  # absolute: true or homing (one of them; a joint with neither stops every job's start until cell.yaml says): the
  # drive reports its true position from power-on, or its encoder
  # is incremental and `ductpaint cmd home` finds the reference (CiA 402 homing mode 6; SI units; a job's
  # start is refused until homed), e.g. for a boom stage on its negative limit switch:
  #   homing: {method: 17, speed_search: 0.05, speed_zero: 0.005, acceleration: 0.5, offset: 0.0, timeout_s: 60}
  # Every joint here is absolute: the simulated arm reports its position from power-on (ductpaint demo paints
  # out of the box). The order `cmd home all` homes in: homing_order (top level), default the boom stages first.
  # jog (optional): {max_velocity: ...} for the hold-to-run jog (default 10 % of velocity_max); the nozzle is
  # held to 250 mm/s whatever it says
  - name: j1
    kind: prismatic
    node_id: 1
    counts_per_unit: 1000000  # 1 um
    sign: 1
    offset_counts: 0
    position_min: 0.0
    position_max: 1.25
    velocity_max: 0.30
    acceleration_max: 1.0
    jerk_max: 8.0
    following_error_window: 0.005
    absolute: true
  - name: j2
    kind: prismatic
    node_id: 2
    counts_per_unit: 1000000  # 1 um
    sign: 1
    offset_counts: 0
    position_min: 0.0
    position_max: 1.25
    velocity_max: 0.30
    acceleration_max: 1.0
    jerk_max: 8.0
    following_error_window: 0.005
    absolute: true
  - name: j3
    kind: prismatic
    node_id: 3
    counts_per_unit: 1000000  # 1 um
    sign: 1
    offset_counts: 0
    position_min: 0.0
    position_max: 1.25
    velocity_max: 0.30
    acceleration_max: 1.0
    jerk_max: 8.0
    following_error_window: 0.005
    absolute: true
  - name: j4  # bend, +/-100 deg
    kind: revolute
    node_id: 4
    counts_per_unit: 166886.0  # 2^20 counts per turn
    sign: 1
    offset_counts: 0
    position_min: -1.745329
    position_max: 1.745329
    velocity_max: 1.2
    acceleration_max: 4.0
    jerk_max: 40.0
    following_error_window: 0.02
    absolute: true
  - name: j5  # bend, +/-100 deg
    kind: revolute
    node_id: 5
    counts_per_unit: 166886.0  # 2^20 counts per turn
    sign: 1
    offset_counts: 0
    position_min: -1.745329
    position_max: 1.745329
    velocity_max: 1.2
    acceleration_max: 4.0
    jerk_max: 40.0
    following_error_window: 0.02
    absolute: true
  - name: j6  # roll about the link, +/-180 deg
    kind: revolute
    node_id: 6
    counts_per_unit: 166886.0  # 2^20 counts per turn
    sign: 1
    offset_counts: 0
    position_min: -3.141593
    position_max: 3.141593
    velocity_max: 1.2
    acceleration_max: 4.0
    jerk_max: 80.0  # light hollow-shaft roll: the gun's wrist
    following_error_window: 0.02
    absolute: true
  - name: j7  # bend, +/-100 deg
    kind: revolute
    node_id: 7
    counts_per_unit: 166886.0  # 2^20 counts per turn
    sign: 1
    offset_counts: 0
    position_min: -1.745329
    position_max: 1.745329
    velocity_max: 1.2
    acceleration_max: 4.0
    jerk_max: 40.0
    following_error_window: 0.02
    absolute: true
  - name: j8  # roll about the link, +/-180 deg
    kind: revolute
    node_id: 8
    counts_per_unit: 166886.0  # 2^20 counts per turn
    sign: 1
    offset_counts: 0
    position_min: -3.141593
    position_max: 3.141593
    velocity_max: 1.2
    acceleration_max: 4.0
    jerk_max: 80.0  # light hollow-shaft roll: the gun's wrist
    following_error_window: 0.02
    absolute: true
  - name: j9  # bend, +/-100 deg
    kind: revolute
    node_id: 9
    counts_per_unit: 166886.0  # 2^20 counts per turn
    sign: 1
    offset_counts: 0
    position_min: -1.745329
    position_max: 1.745329
    velocity_max: 1.2
    acceleration_max: 4.0
    jerk_max: 40.0
    following_error_window: 0.02
    absolute: true
  - name: j10  # roll about the link, +/-210 deg
    kind: revolute
    node_id: 10
    counts_per_unit: 166886.0  # 2^20 counts per turn
    sign: 1
    offset_counts: 0
    position_min: -3.665191
    position_max: 3.665191
    velocity_max: 1.2
    acceleration_max: 4.0
    jerk_max: 80.0  # light hollow-shaft roll: the gun's wrist
    following_error_window: 0.02
    absolute: true
gun:
  node_id: 11
  valve_on_delay_s: 0.040
  valve_off_delay_s: 0.024
  flux_min_l_min: 0.05
  flux_max_l_min: 0.30
fixture:  # where the duct's fixture can hold the inlet relative to the boom (ductpaint plan --place)
  boom_behind_inlet_m: 1.9          # the boom base behind the inlet, on its axis, unless placed otherwise
  behind_range_m: [1.8, 2.0]        # the fixture slides the duct along the boom axis within this
  height_range_m: [-0.10, 0.10]     # ... raises or lowers the inlet axis against the boom axis (boom above: +)
  lateral_range_m: [-0.10, 0.10]    # ... shifts it sideways (boom to the right, looking downstream: +)
zenoh:
  mode: peer
  listen: [tcp/127.0.0.1:7447]
  connect: []
  prefix: ductpaint/cell1
run_dir: ../runs
