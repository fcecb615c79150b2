# The Wonik Allegro Hand (URDF import, 16 joints) driven through named postures of
# configs/hands/allegro_hand.yaml in free space: open, fist, pinch (thumb and index tip
# to tip), tripod, open. Joint-space drive (minimum-jerk interpolation, computed-torque
# PD with Pinocchio's inverse dynamics as feedforward), fingers up, palm facing +x.
# Success: the joints track their targets (RMS error below 0.02 rad) and the hand ends
# in its open posture.
name: allegro_postures
description: "Allegro Hand: postures in sequence, joint drive, free space"
hand: ../hands/allegro_hand.yaml
units: mm
angles: deg
physics: {dt: 0.001, duration: 6.0, gravity: [0, 0, -9.81], substeps: 4, seed: 0}
drive:
  mode: joint
  interpolation: min_jerk
  keyframes:
    - {t: 0.0, posture: open}
    - {t: 1.2, posture: fist}
    - {t: 2.4, posture: pinch}
    - {t: 3.6, posture: tripod}
    - {t: 4.8, posture: open}
outputs: {rate: 100}
success:
  max_tracking_rms: 0.02
  final_posture: open
  final_posture_tol: 0.02
