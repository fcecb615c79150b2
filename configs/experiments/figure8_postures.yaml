# The paper's Figure 8, "Multiple Postures": the paper's hand driven through a
# sequence of its named postures in free space (joint-space drive, minimum-jerk
# interpolation, PD with inertia-scaled gains and inverse-dynamics feedforward).
# Success: the joints track their targets (RMS error below 0.02 rad) and the
# hand ends in its open posture.
name: figure8_postures
description: "Paper Fig. 8: postures in sequence, joint drive, free space"
hand: ../hands/paper_hand.yaml
units: mm
angles: deg
physics: {dt: 0.001, duration: 6.0, gravity: [0, 0, -9.81], seed: 0}
drive:
  mode: joint
  interpolation: min_jerk
  keyframes:
    - {t: 0.0, posture: open}
    - {t: 1.2, posture: curl}
    - {t: 2.4, posture: spread}
    - {t: 3.6, posture: figure5}
    - {t: 4.8, posture: open}
outputs: {rate: 100}
success:
  max_tracking_rms: 0.02
  final_posture: open
  final_posture_tol: 0.02
