# A power grasp through the TetherIA Aero Hand's six tendon actuators: the hand lies
# horizontal beside an upright can (fingers along world +x, palm facing world +y, index
# on top: world rpy [180, -90, 0] is the palm-frame matrix [[0,0,1],[0,-1,0],[1,0,0]]),
# so the fingers, which flex in the palm's y-z plane, curl round the can's axis (the
# palm's x). The thumb's abduction spring (configs/hands/aero_hand.yaml, joints:) swings
# it in front of the palm in the first 0.5 s; then the four finger flexors pull in 30 mm
# (25 mm for the pinky, which meets the can first), the thumb's th1 (CMC flexion) 7 mm
# and th2 (MCP = IP) 20 mm, and the hand lifts the can by 50 mm. Each flexor is slack
# for its first ~3 mm; the 10000 N/m tendons then stretch against the can: tensions stay
# below 55 N (the fingers' own opening spring tendons carry about 60 N).
# Success: the can rises with the hand (at least 40 mm), slips less than 3 mm over the
# hold, and thumb and all four fingers touch it; no tension at its limit.
# physics.substeps 2: measured on this experiment, the can's slip over the hold is 0.03 mm
# and the largest squeeze 10.5 can weights, against 0.19 mm and 20.3 at 1 substep. The
# energy check covers no free motion here (the base is driven); with the base fixed (the same
# pulls, no lift) the hand gains 9e-8 J in 1.09 s of free motion at 2 substeps, 1.8e-7 J at 1.
name: aero_power_grasp
description: "Aero Hand, tendon drive: wrap an upright can and lift it off the table"
hand: ../hands/aero_hand.yaml
units: mm
angles: deg
physics: {dt: 0.001, duration: 5.0, gravity: [0, 0, -9.81], solver_iterations: 80, substeps: 2, seed: 0}
scene:
  hand_pose: {xyz: [0, 0, 100], rpy: [180, -90, 0]}
  table: {height: 0, size: [400, 400], friction: 1.0}
  objects:
    # Against the palm's face (palm y = -24.5 mm: world y 24.5 + radius), under the proximal phalanges.
    - {name: can, shape: cylinder, radius: 25, height: 160, mass: 0.15, friction: 1.0, pose: {xyz: [89, 49.5, 80]}}
drive:
  mode: tendon
  interpolation: linear
  keyframes:
    - {t: 0.0, pull: {right_index_a_tendon: 0, right_middle_a_tendon: 0, right_ring_a_tendon: 0, right_pinky_a_tendon: 0, right_th1_a_tendon: 0, right_th2_a_tendon: 0}, hand_xyz: [0, 0, 100]}
    - {t: 0.5, pull: {right_index_a_tendon: 0, right_middle_a_tendon: 0, right_ring_a_tendon: 0, right_pinky_a_tendon: 0, right_th1_a_tendon: 0, right_th2_a_tendon: 0}}
    - {t: 2.0, pull: {right_index_a_tendon: 30, right_middle_a_tendon: 30, right_ring_a_tendon: 30, right_pinky_a_tendon: 25, right_th1_a_tendon: 7, right_th2_a_tendon: 20}}
    - {t: 2.5, pull: {right_index_a_tendon: 30, right_middle_a_tendon: 30, right_ring_a_tendon: 30, right_pinky_a_tendon: 25, right_th1_a_tendon: 7, right_th2_a_tendon: 20}, hand_xyz: [0, 0, 100]}
    - {t: 3.5, pull: {right_index_a_tendon: 30, right_middle_a_tendon: 30, right_ring_a_tendon: 30, right_pinky_a_tendon: 25, right_th1_a_tendon: 7, right_th2_a_tendon: 20}, hand_xyz: [0, 0, 150]}
outputs: {rate: 100}
metrics:
  hold_window: [3.8, 5.0]
success:
  lifted: can
  min_lift: 40
  max_slip: 3
  min_contacts: 5
  touching: [thumb, index, middle, ring, pinky]
  max_tension_limit_hits: 0
