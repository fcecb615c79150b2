# One two-joint finger with the tendon friction real hands have: its flexor
# runs in a Bowden sheath (180 deg of bend, PTFE-lined: mu 0.1) from the motor
# to the palm, then through two eyelets on the proximal phalanx and one on the
# distal, each with mu 0.1; an elastic extensor on the back of the finger
# wraps over both knuckles (cylinder wrap surfaces coaxial with the joints,
# radius 9 mm, side points choosing the dorsal side) with mu 0.1 on each and
# on its eyelet. Pulling the flexor in and paying it out traces a hysteresis
# loop (configs/experiments/friction_hysteresis.yaml; `handpipe tendons`
# plots the quasi-static loop). The finger is the gripper3 finger.
name: friction_finger
units: mm
angles: deg
density: 1250
palm: {margin: 6, length: 0, thickness: 12, rpy: [90, 0, 0]}
fingers:
  - {name: f, type: index2, lengths: [60, 45], width: 20, height: 16, base: {xyz: [0, 0, 6]}, style: box}
postures:
  open: {}
  close: {f: [50, 40]}
# A joint's entry below overrides what it gives of joint_defaults (its damping is repeated
# there only for clarity). Without joint damping the capstan torques, which depend on the
# posture but derive from no potential, keep a 6 Hz wobble of the two joints going while the
# flexor releases (a flutter: velocity reversals of the proximal joint); 0.002 N m s/rad damps it.
joint_defaults: {stiffness: 0.0, damping: 0.002}
joints:
  f_j1: {stiffness: 0.12, damping: 0.002}
  f_j2: {stiffness: 0.06, damping: 0.002}
actuators:
  close: {max_pull: 30, max_speed: 60, max_force: 150, time_constant: 0.05}
  extend: {max_pull: 5}   # the extensor: a passive spring tendon here (never pulled)
tendons:
  - name: flexor
    actuator: close
    stiffness: 2000        # Dyneema line and a 2 N/mm series spring, N/m
    tension_limits: [0, 60]
    sheath: {bend: 180, friction: 0.1}
    path:
      - {link: palm, xyz: [0, -4, -14]}
      - {link: f_l1, xyz: [4, 10, 0], friction: 0.1}
      - {link: f_l1, xyz: [48, 10, 0], friction: 0.1}
      - {link: f_l1, xyz: [60, 0, 0], wrap: cylinder, radius: 6, side: [60, 20, 0], friction: 0.1}
      - {link: f_l2, xyz: [12, 10, 0], friction: 0.1}
      - {link: f_l2, xyz: [38, 9, 0]}
  - name: extensor
    actuator: extend
    stiffness: 300
    pretension: 0.5
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [0, 10, -8]}
      - {link: f_l1, xyz: [0, 0, 0], wrap: cylinder, radius: 9, side: [0, -20, 0], friction: 0.1}
      - {link: f_l1, xyz: [30, -10, 0], friction: 0.1}
      - {link: f_l1, xyz: [60, 0, 0], wrap: cylinder, radius: 9, side: [60, -20, 0], friction: 0.1}
      - {link: f_l2, xyz: [20, -10, 0]}
