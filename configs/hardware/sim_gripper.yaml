# The three-finger gripper's single motor ("close") on a simulated CiA 402
# drive on python-can's in-process 'virtual' bus: no hardware needed.
# Positions are the actuator's pull-in in m (the trajectory's u/close).
hand: ../hands/gripper3.yaml
hand_name: gripper3   # the hand's name: hil refuses a run of any other hand
bus:
  interface: virtual
  channel: handpipe_sim
  bitrate: 1000000
  fd: false
actuators:
  - name: close
    kind: actuator
    node_id: 1
    protocol: cia402
    units_per_count: 1.0e-6     # 1 um per count
    direction: 1
    zero_offset: 0
    min: 0.0                    # the hand's min_pull, m
    max: 0.030                  # the hand's max_pull (30 mm), m
    max_velocity: 0.06          # the hand's max_speed (60 mm/s), m/s
    max_acceleration: 1.2       # m/s^2: full speed in 50 ms (the motor's time constant)
    max_torque: 150             # the hand's max_force, N
loop:
  rate_hz: 100
  feedback_timeout_s: 0.05
  heartbeat_ms: 100
  following_error_max: 0.002    # 2 mm
  on_end: disable
