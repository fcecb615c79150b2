# A power grasp through tendon actuation: the gripper hangs fingers-down over a
# cylinder standing on a table; its one motor pulls the three flexors in, the
# fingers wrap the cylinder, and the hand lifts by 60 mm. Success: the cylinder
# rises with the hand (at least 40 mm) and slips less than 3 mm while held.
name: power_grasp
description: "Gripper, tendon drive: wrap a cylinder and lift it off the table"
hand: ../hands/gripper3.yaml
units: mm
angles: deg
physics: {dt: 0.001, duration: 5.0, gravity: [0, 0, -9.81], solver_iterations: 80, seed: 0}
scene:
  hand_pose: {xyz: [0, 0, 126], rpy: [180, 0, 0]}
  table: {height: 0, size: [400, 400], friction: 1.0}
  objects:
    - {name: can, shape: cylinder, radius: 25, height: 90, mass: 0.12, friction: 1.0, pose: {xyz: [0, 30, 45]}}
drive:
  mode: tendon
  interpolation: linear
  keyframes:
    - {t: 0.0, pull: {close: 0}, hand_xyz: [0, 0, 126]}
    - {t: 1.5, pull: {close: 18}}
    - {t: 2.0, pull: {close: 18}, hand_xyz: [0, 0, 126]}
    - {t: 3.5, pull: {close: 18}, hand_xyz: [0, 0, 186]}
outputs: {rate: 100}
metrics:
  hold_window: [3.8, 5.0]
success:
  lifted: can
  min_lift: 40
  max_slip: 3
  min_contacts: 3
  touching: [left, right, opposed]
  max_tension_limit_hits: 0
