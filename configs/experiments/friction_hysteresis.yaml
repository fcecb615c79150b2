# Tendon friction in dynamics: the friction finger's flexor is pulled in by
# 20 mm over 2 s, held, and paid out again over 2 s. With friction the finger
# flexes less on the way in than it extends on the way out at the same pull-in
# (the loop of q vs u in the trajectory and the report), the insertion sees
# less tension than the motor when pulling and more when releasing
# (tension_insertion/<tendon> vs tension_motor/<tendon>), and metrics.json
# reports the energy friction dissipated per tendon. Slow enough to be
# quasi-static: the branches match handpipe's statics (see the tests).
name: friction_hysteresis
description: "Pull in and release a finger whose tendons have capstan friction and a Bowden sheath"
hand: ../hands/friction_finger.yaml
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
    - {t: 2.0, pull: {close: 20}}
    - {t: 2.5, pull: {close: 20}}
    - {t: 4.5, pull: {close: 0}}
outputs: {rate: 100}
success:
  max_tension_limit_hits: 0
