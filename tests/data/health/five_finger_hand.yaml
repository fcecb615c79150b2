# A five-finger test hand, written as a new user would from the README: a
# thumb (thumb1) opposing four planar fingers (index2) on a flat palm plate,
# all driven by ONE motor ("close") that pulls six via-point flexors; joint
# springs open the fingers again. The ring finger's DIP follows its PIP
# (ring_j3 = 0.75 ring_j2, a URDF mimic / PyBullet gear constraint).
# Hand frame: z along the fingers, x across the palm, palm facing -y. The
# plate is turned (palm.rpy) so its outline lies in the hand's x-y plane and
# its thickness along z, the fingers standing up from it. The thumb stands
# 70 mm across the plate, turned 180 deg about z, so it curls toward +y, at
# the fingers. Sizes are those of a small adult hand / a printed robot hand.
#
# Eyelets are on the palmar side of every phalanx: +y in every link frame
# (finger links: link y = hand -y; thumb links l2..l4: link y = hand +y; see
# `handpipe fk --all --json`); thumb_l1 is the zero-length abduction knuckle,
# with no eyelets: the thumb's flexors run in the plane of its abduction axis,
# so only its spring holds the abduction.
name: five_finger_hand
units: mm
angles: deg
density: 1250            # PLA
palm:
  margin: 6
  length: 0
  thickness: 12
  rpy: [90, 0, 0]
fingers:
  - name: thumb
    type: thumb1         # abduction, then three flexion joints
    lengths: [38, 30, 24]
    width: 18
    height: 16
    base: {xyz: [0, -80, 6], rpy: [0, 0, 180]}
    style: box
  - name: index
    type: index2         # planar: MCP, PIP, DIP flexion
    lengths: [44, 26, 20]
    width: 15
    height: 15
    base: {xyz: [-25.5, 0, 6]}
    style: box
  - name: middle
    type: index2
    lengths: [46, 28, 20]
    width: 15
    height: 15
    base: {xyz: [-8.5, 0, 6]}
    style: box
  - name: ring
    type: index2
    lengths: [44, 27, 19]
    width: 15
    height: 15
    base: {xyz: [8.5, 0, 6]}
    style: box
  - name: little
    type: index2
    lengths: [36, 22, 18]
    width: 14
    height: 14
    base: {xyz: [25.5, 0, 6]}
    style: box
postures:
  open: {}
  wrap:
    thumb: [0, 20, 30, 30]
    index: [20, 30, 30]
    middle: [20, 30, 30]
    ring: [20, 40, 30]
    little: [20, 30, 30]

couplings:
  - {joint: ring_j3, follows: ring_j2, ratio: 0.75}

# Springs open the hand; the distal springs are the softer ones, so the
# fingers curl from the tip down. The thumb's abduction has no tendon, only a
# stiff spring.
joint_defaults: {stiffness: 0.0, damping: 0.005}
joints:
  thumb_j1: {stiffness: 0.5}
  thumb_j2: {stiffness: 0.04}
  thumb_j3: {stiffness: 0.3, damping: 0.02}
  thumb_j4: {stiffness: 0.3, damping: 0.02}
  index_j1: {stiffness: 0.03}
  index_j2: {stiffness: 0.08, damping: 0.02}
  index_j3: {stiffness: 0.08, damping: 0.02}
  middle_j1: {stiffness: 0.03}
  middle_j2: {stiffness: 0.08, damping: 0.02}
  middle_j3: {stiffness: 0.08, damping: 0.02}
  ring_j1: {stiffness: 0.03}
  ring_j2: {stiffness: 0.08, damping: 0.02}
  ring_j3: {stiffness: 0.08, damping: 0.02}
  little_j1: {stiffness: 0.03}
  little_j2: {stiffness: 0.08, damping: 0.02}
  little_j3: {stiffness: 0.08, damping: 0.02}
actuators:
  close: {max_pull: 35, max_speed: 60, max_force: 250, time_constant: 0.05}
# Six flexors on the one motor: one per digit plus a short thumb flexor (to
# the thumb's proximal phalanx only: the thumb opposes four fingers).
# Series-elastic (Dyneema line and a 2 N/mm spring at the motor), N/m.
tendons:
  - name: thumb_flexor
    actuator: close
    stiffness: 3000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [0, -76, -14]}
      - {link: thumb_l2, xyz: [4, 9, 0]}
      - {link: thumb_l2, xyz: [28, 9, 0]}
      - {link: thumb_l3, xyz: [10, 9, 0]}
      - {link: thumb_l3, xyz: [20, 9, 0]}
      - {link: thumb_l4, xyz: [10, 8, 0]}
      - {link: thumb_l4, xyz: [20, 8, 0]}
  - name: thumb_short_flexor
    actuator: close
    gain: 0.6              # a smaller pulley on the motor shaft: its path is short
    stiffness: 4000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [0, -75, -14]}
      - {link: thumb_l2, xyz: [4, 8, 0]}
      - {link: thumb_l2, xyz: [34, 8, 0]}
  - name: index_flexor
    actuator: close
    gain: 0.5
    stiffness: 2000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [-25.5, -4, -14]}
      - {link: index_l1, xyz: [4, 9, 0]}
      - {link: index_l1, xyz: [34, 9, 0]}
      - {link: index_l2, xyz: [10, 9, 0]}
      - {link: index_l2, xyz: [16, 9, 0]}
      - {link: index_l3, xyz: [10, 8, 0]}
      - {link: index_l3, xyz: [16, 8, 0]}
  - name: middle_flexor
    actuator: close
    gain: 0.5
    stiffness: 2000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [-8.5, -4, -14]}
      - {link: middle_l1, xyz: [4, 9, 0]}
      - {link: middle_l1, xyz: [36, 9, 0]}
      - {link: middle_l2, xyz: [10, 9, 0]}
      - {link: middle_l2, xyz: [18, 9, 0]}
      - {link: middle_l3, xyz: [10, 8, 0]}
      - {link: middle_l3, xyz: [16, 8, 0]}
  - name: ring_flexor
    actuator: close
    gain: 0.5
    stiffness: 2000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [8.5, -4, -14]}
      - {link: ring_l1, xyz: [4, 9, 0]}
      - {link: ring_l1, xyz: [34, 9, 0]}
      - {link: ring_l2, xyz: [10, 9, 0]}
      - {link: ring_l2, xyz: [17, 9, 0]}
      - {link: ring_l3, xyz: [9, 8, 0]}
      - {link: ring_l3, xyz: [15, 8, 0]}
  - name: little_flexor
    actuator: close
    gain: 0.5
    stiffness: 2000
    tension_limits: [0, 60]
    path:
      - {link: palm, xyz: [25.5, -4, -14]}
      - {link: little_l1, xyz: [4, 8, 0]}
      - {link: little_l1, xyz: [27, 8, 0]}
      - {link: little_l2, xyz: [9, 8, 0]}
      - {link: little_l2, xyz: [14, 8, 0]}
      - {link: little_l3, xyz: [9, 7, 0]}
      - {link: little_l3, xyz: [14, 7, 0]}
