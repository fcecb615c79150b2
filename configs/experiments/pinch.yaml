# A precision pinch: thumb and index of the two-digit hand (human-like
# segments, thumb mounted to oppose the index pad) close on an 18 mm sphere that
# is handed over (held in place until 1.3 s, then released), and the hand lifts
# it by 40 mm. Joint-space drive to the hand's 'pinch' posture, whose pads would
# squeeze the sphere by 4 mm; computed-torque PD at 100 rad/s.
# Success: the sphere is held between the two distal pads (both touching),
# rises with the hand by at least 25 mm and slips less than 3 mm over the hold.
name: pinch
description: "Two-digit hand, joint drive: tip pinch of a small sphere, then lift"
hand: ../hands/thumb_index.yaml
units: mm
angles: deg
physics: {dt: 0.001, duration: 3.5, gravity: [0, 0, -9.81], solver_iterations: 80, seed: 0}
scene:
  objects:
    - {name: ball, shape: sphere, radius: 9, mass: 0.01, friction: 1.0, pose: {xyz: [-23.2, -88.1, 9.2]}, held_until: 1.3}
drive:
  mode: joint
  interpolation: min_jerk
  gains: {bandwidth: 100}
  keyframes:
    # The thumb starts swung aside (abducted 30 deg, pad already turned as in the pinch):
    # in the open posture its pad overlapped the held sphere by 15 mm, which the physics
    # checks report (the sphere was pushed out of it with 30 N at the first step).
    - {t: 0.0, posture: open, q: {thumb_j1: 30, thumb_j3: -10, thumb_j4: -10}, hand_xyz: [0, 0, 0]}
    - {t: 1.0, posture: pinch}
    - {t: 1.6, posture: pinch, hand_xyz: [0, 0, 0]}
    - {t: 2.6, posture: pinch, hand_xyz: [0, 0, 40]}
outputs: {rate: 100}
metrics:
  hold_window: [2.8, 3.5]
success:
  lifted: ball
  min_lift: 25
  max_slip: 3
  touching: [thumb, index]
