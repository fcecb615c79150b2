# The Aero Hand's six tendon actuators (four finger flexors, the thumb's th1 and th2)
# on simulated CiA 402 drives on python-can's in-process 'virtual' bus, one drive per
# actuator: no hardware needed. Positions are each actuator's pull-in in m (the
# trajectory's u/<actuator>); [min, max] is the actuator's pull range, 0 .. l_max - l_min
# of its MuJoCo position actuator's ctrlrange (51.867 mm fingers, 12.237 mm th1, 30.57 mm th2).
# The hand file gives no speed or force limit: max_velocity 0.05 m/s is 2.5x the fastest
# pull of aero_power_grasp (20 mm/s), max_acceleration 2.5 m/s^2 covers its linear ramps'
# corners (2 m/s^2 sampled at 100 Hz). The spring tendons (if_spring0, ...) are passive:
# handpipe lists them as actuators of their own, with no drive here.
hand: ../hands/aero_hand.yaml
hand_name: aero_hand   # the hand's name: hil refuses a run of any other hand
bus:
  interface: virtual
  channel: handpipe_sim
  bitrate: 1000000
  fd: false
actuators:
  - {name: right_index_a_tendon, kind: actuator, node_id: 1, protocol: cia402, units_per_count: 1.0e-6,
     min: 0.0, max: 0.051867, max_velocity: 0.05, max_acceleration: 2.5}
  - {name: right_middle_a_tendon, kind: actuator, node_id: 2, protocol: cia402, units_per_count: 1.0e-6,
     min: 0.0, max: 0.051867, max_velocity: 0.05, max_acceleration: 2.5}
  - {name: right_ring_a_tendon, kind: actuator, node_id: 3, protocol: cia402, units_per_count: 1.0e-6,
     min: 0.0, max: 0.051867, max_velocity: 0.05, max_acceleration: 2.5}
  - {name: right_pinky_a_tendon, kind: actuator, node_id: 4, protocol: cia402, units_per_count: 1.0e-6,
     min: 0.0, max: 0.051867, max_velocity: 0.05, max_acceleration: 2.5}
  - {name: right_th1_a_tendon, kind: actuator, node_id: 5, protocol: cia402, units_per_count: 1.0e-6,
     min: 0.0, max: 0.012237, max_velocity: 0.05, max_acceleration: 2.5}
  - {name: right_th2_a_tendon, kind: actuator, node_id: 6, protocol: cia402, units_per_count: 1.0e-6,
     min: 0.0, max: 0.03057, max_velocity: 0.05, max_acceleration: 2.5}
loop:
  rate_hz: 100
  feedback_timeout_s: 0.05
  heartbeat_ms: 100
  following_error_max: 0.002    # 2 mm
  on_end: disable
