# A tendon excursion sweep: the gripper's one motor slowly pulls its three
# flexors in by 25 mm over 4 s and holds, in free space with gravity; the
# trajectory records how the fingers curl against their springs (posture vs
# pull-in, in dynamics). Slow enough to be quasi-static: the final posture
# matches handpipe's forward statics for the same pull (see the tests).
name: tendon_sweep
description: "Slow flexor pull on the under-actuated gripper: curl vs pull-in"
hand: ../hands/gripper3.yaml
units: mm
angles: deg
physics: {dt: 0.001, duration: 5.0, gravity: [0, 0, -9.81], seed: 0}
scene:
  hand_pose: {xyz: [0, 0, 300]}
drive:
  mode: tendon
  interpolation: linear
  keyframes:
    - {t: 0.0, pull: {close: 0}}
    - {t: 4.0, pull: {close: 25}}
outputs: {rate: 100}
success:
  max_tension_limit_hits: 0
