# The paper hand's first finger (f1, four joints) on four simulated CiA 402
# joint drives on python-can's in-process 'virtual' bus. Limits sit inside
# the hand's joint limits (f1_j1 [-10, 90] deg, f1_j2 [-20, 20] deg,
# f1_j3 and f1_j4 [0, 90] deg) with a small margin; positions in rad.
# f1_j3 and f1_j4 rest on their 0 limit, which the drives share (a drive may
# not reach past the hand's limit): the simulation dips up to 6 micro-rad
# below it, which loop.limit_tolerance (default 1e-5 rad) clips onto the limit.
hand: ../hands/paper_hand.yaml
hand_name: paper_hand   # the hand's name: hil refuses a run of any other hand
bus:
  interface: virtual
  channel: handpipe_sim
  bitrate: 1000000
actuators:
  - {name: f1_j1, kind: joint, node_id: 1, protocol: cia402, units_per_count: 1.0e-5,
     min: -0.15, max: 1.55, max_velocity: 3.0, max_acceleration: 30.0}
  - {name: f1_j2, kind: joint, node_id: 2, protocol: cia402, units_per_count: 1.0e-5,
     min: -0.33, max: 0.33, max_velocity: 3.0, max_acceleration: 30.0}
  - {name: f1_j3, kind: joint, node_id: 3, protocol: cia402, units_per_count: 1.0e-5,
     min: 0.0, max: 1.55, max_velocity: 3.0, max_acceleration: 30.0}
  - {name: f1_j4, kind: joint, node_id: 4, protocol: cia402, units_per_count: 1.0e-5,
     min: 0.0, max: 1.55, max_velocity: 3.0, max_acceleration: 30.0}
loop:
  rate_hz: 100
  feedback_timeout_s: 0.05
  heartbeat_ms: 100
  following_error_max: 0.05     # rad (about 3 deg)
  on_end: rest
  rest_posture: open
