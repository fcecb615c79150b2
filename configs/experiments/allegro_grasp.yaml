# A tripod grasp with the Allegro Hand (URDF import, joint drive): a 40 mm, 50 g sphere is
# handed over in front of the palm (held in place until 1.3 s, then released); the thumb
# (from below) and the index and middle tips (from above) close on it in the hand's
# 'tripod' posture, whose pads would squeeze it by 2-5 mm, and the hand lifts it by 40 mm.
# Computed-torque PD at 100 rad/s (the default 40 rad/s grips a 50 g sphere too softly).
# Success: the sphere rises with the hand by at least 25 mm and slips less than 3 mm over
# the hold, with thumb, index and middle touching it.
name: allegro_grasp
description: "Allegro Hand, joint drive: tripod grasp of a sphere handed over, then lift"
hand: ../hands/allegro_hand.yaml
units: mm
angles: deg
physics: {dt: 0.001, duration: 3.5, gravity: [0, 0, -9.81], solver_iterations: 80, seed: 0}
scene:
  objects:
    - {name: ball, shape: sphere, radius: 20, mass: 0.05, friction: 1.0, pose: {xyz: [97.3, 29.6, 23.3]}, held_until: 1.3}
drive:
  mode: joint
  interpolation: min_jerk
  gains: {bandwidth: 100}
  keyframes:
    - {t: 0.0, posture: open, hand_xyz: [0, 0, 0]}
    - {t: 1.0, posture: tripod}
    - {t: 1.6, posture: tripod, hand_xyz: [0, 0, 0]}
    - {t: 2.6, posture: tripod, hand_xyz: [0, 0, 40]}
outputs: {rate: 100}
metrics:
  hold_window: [2.8, 3.5]
success:
  lifted: ball
  min_lift: 25
  max_slip: 3
  touching: [thumb, index, middle]
