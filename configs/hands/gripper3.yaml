# A three-finger gripper: two fingers side by side facing a third, each a
# planar two-phalanx finger (Table I "index2"), on a flat palm plate.
# The plate is turned (palm.rpy) so its outline lies in the hand's x-y plane
# and its thickness runs along z, the fingers standing up from it.
name: gripper3
units: mm
angles: deg
density: 1250            # PLA
palm:
  margin: 6
  length: 0
  thickness: 12
  rpy: [90, 0, 0]
fingers:
  - name: left
    type: index2
    lengths: [60, 45]
    width: 20
    height: 16
    base: {xyz: [-30, 0, 6]}
    style: box
  - name: right
    type: index2
    lengths: [60, 45]
    width: 20
    height: 16
    base: {xyz: [30, 0, 6]}
    style: box
  - name: opposed
    type: index2
    lengths: [60, 45]
    width: 20
    height: 16
    base: {xyz: [0, -70, 6], rpy: [0, 0, 180]}
    style: box
postures:
  open: {}
  close:
    left: [50, 40]
    right: [50, 40]
    opposed: [50, 40]
  pinch:
    left: [30, 60]
    right: [30, 60]
    opposed: [30, 60]

# Under-actuated: one motor ("close") pulls the three flexors through a
# differential; each flexor runs through eyelets on its finger (via points)
# and springs open the fingers again. The distal spring is the softer one, so
# the distal phalanx curls first (moment arm over spring stiffness is larger
# there). The eyelets either side of the middle joint sit 12 mm from it and
# 10 mm off the phalanx axis, so they do not meet before 100 degrees of flexion;
# the line from the palm exit to the first eyelet stays on the palm side of the
# base joint up to about 100 degrees too, so both moment arms stay positive.
joint_defaults: {stiffness: 0.0, damping: 0.005}
joints:
  left_j1: {stiffness: 0.12}
  left_j2: {stiffness: 0.06}
  right_j1: {stiffness: 0.12}
  right_j2: {stiffness: 0.06}
  opposed_j1: {stiffness: 0.12}
  opposed_j2: {stiffness: 0.06}
actuators:
  close: {max_pull: 30, max_speed: 60, max_force: 150, time_constant: 0.05}
tendons:
  - name: left_flexor
    actuator: close
    stiffness: 2000        # series-elastic: Dyneema line and a 2 N/mm spring at the motor, N/m
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [-30, -4, -14]}
      - {link: left_l1, xyz: [4, 10, 0]}
      - {link: left_l1, xyz: [48, 10, 0]}
      - {link: left_l2, xyz: [12, 10, 0]}
      - {link: left_l2, xyz: [38, 9, 0]}
  - name: right_flexor
    actuator: close
    stiffness: 2000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [30, -4, -14]}
      - {link: right_l1, xyz: [4, 10, 0]}
      - {link: right_l1, xyz: [48, 10, 0]}
      - {link: right_l2, xyz: [12, 10, 0]}
      - {link: right_l2, xyz: [38, 9, 0]}
  - name: opposed_flexor
    actuator: close
    stiffness: 2000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [0, -66, -14]}
      - {link: opposed_l1, xyz: [4, 10, 0]}
      - {link: opposed_l1, xyz: [48, 10, 0]}
      - {link: opposed_l2, xyz: [12, 10, 0]}
      - {link: opposed_l2, xyz: [38, 9, 0]}
