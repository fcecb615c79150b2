# Power grasp of a box by tendon action: the five-finger test hand hangs
# fingers-down over an 80 g box (50 x 40 x 60 mm) standing on a table; its one
# motor pulls the six flexors in, the four fingers close on one face of the
# box and the thumb on the opposite one, and the hand lifts by 40 mm.
# Success: the box rises with the hand (at least 20 mm) and slips less than
# 3 mm while held, touched by the thumb and the (coupled) ring finger.
name: box_grasp
description: "Five-finger hand, one motor, six tendons: close on a box and lift it"
hand: five_finger_hand.yaml
units: mm
angles: deg
# Two physics substeps (Bullet at 0.5 ms, tendons at 1 ms): at one, a stick-slip of the
# thumb pad on the box pushed thumb_j4 2.2 deg past its limit in one step during the lift
# (the physics checks fail the run); at two it stays within 0.6 deg.
physics: {dt: 0.001, duration: 3.0, gravity: [0, 0, -9.81], solver_iterations: 80, substeps: 2, seed: 0}
scene:
  hand_pose: {xyz: [0, 0, 104], rpy: [180, 0, 0]}
  table: {height: 0, size: [400, 400], friction: 1.0}
  objects:
    - {name: box, shape: box, size: [50, 40, 60], mass: 0.08, friction: 1.0, pose: {xyz: [0, 39.5, 30]}}
drive:
  mode: tendon
  interpolation: linear
  keyframes:
    - {t: 0.0, pull: {close: 0}, hand_xyz: [0, 0, 104]}
    - {t: 1.0, pull: {close: 20}}
    - {t: 1.3, pull: {close: 20}, hand_xyz: [0, 0, 104]}
    - {t: 2.2, pull: {close: 20}, hand_xyz: [0, 0, 144]}
outputs: {rate: 100}
metrics:
  hold_window: [2.4, 3.0]
success:
  lifted: box
  min_lift: 20
  max_slip: 3
  min_contacts: 2
  touching: [thumb, ring]
  max_tension_limit_hits: 0
