# The paper's own hand: the three fingers of its Figure 5 (index1 [3 3 2],
# index2 [5 4 2], index3 [3 3 4 2], bases translated along x by -2 and +2)
# plus a thumb1, on one generated palm. The paper gives no unit; we read cm.
name: paper_hand
units: cm
angles: deg
fingers:
  - name: f1
    type: index1
    lengths: [3, 3, 2]
    base: {xyz: [-2, 0, 0]}
  - name: f2
    type: index2
    lengths: [5, 4, 2]
    base: {xyz: [2, 0, 0]}
  - name: f3
    type: index3
    lengths: [3, 3, 4, 2]
  - name: thumb
    type: thumb1
    lengths: [3, 2.5, 2]
    base: {xyz: [-3.5, 0, -3.5], rpy: [0, -50, 90]}
    style: box
palm:
  margin: 0.3
  length: 6
postures:
  # Figure 5 sets f(1).CurrentJoints = [pi/6 0 pi/6 pi/6].
  figure5: {f1: [30, 0, 30, 30]}
  open: {}
  curl: {f1: [45, 0, 60, 45], f2: [45, 60, 45], f3: [0, 40, 60, 45, 30], thumb: [30, 30, 40, 30]}
  spread: {f1: [10, -15, 10, 10], f3: [15, 20, 10, 10, 10], thumb: [60, 0, 10, 10]}

# Tendons. f1 has 2n routing: an antagonistic pair of pulleys on each of its
# 4 joints (8 tendons). f2 has n+1 routing: one flexor over all 3 joints and an
# extensor per joint (4 tendons). f3 is under-actuated: one flexor across its
# four flexion joints, springs return them, and its last joint follows the one
# before (DIP = 0.8 PIP, a URDF <mimic>). The thumb has no tendons.
joint_defaults: {stiffness: 0.0, damping: 0.002}
joints:
  f3_j2: {stiffness: 0.08}
  f3_j3: {stiffness: 0.05}
  f3_j4: {stiffness: 0.03}
  f3_j1: {stiffness: 0.05}
couplings:
  - {joint: f3_j5, follows: f3_j4, ratio: 0.8}
actuators:
  f3_motor: {max_pull: 3, max_speed: 5, max_force: 80}
tendons:
  - {name: f1_j1_flex, pulleys: [{joint: f1_j1, radius: 0.8}], stiffness: 20000}
  - {name: f1_j1_ext, pulleys: [{joint: f1_j1, radius: 0.8, side: extensor}], stiffness: 20000}
  - {name: f1_j2_flex, pulleys: [{joint: f1_j2, radius: 0.5}], stiffness: 20000}
  - {name: f1_j2_ext, pulleys: [{joint: f1_j2, radius: 0.5, side: extensor}], stiffness: 20000}
  - {name: f1_j3_flex, pulleys: [{joint: f1_j3, radius: 0.6}], stiffness: 20000}
  - {name: f1_j3_ext, pulleys: [{joint: f1_j3, radius: 0.6, side: extensor}], stiffness: 20000}
  - {name: f1_j4_flex, pulleys: [{joint: f1_j4, radius: 0.4}], stiffness: 20000}
  - {name: f1_j4_ext, pulleys: [{joint: f1_j4, radius: 0.4, side: extensor}], stiffness: 20000}
  - name: f2_flexor
    pulleys: [{joint: f2_j1, radius: 0.8}, {joint: f2_j2, radius: 0.6}, {joint: f2_j3, radius: 0.4}]
  - {name: f2_ext1, pulleys: [{joint: f2_j1, radius: 0.6, side: extensor}]}
  - {name: f2_ext2, pulleys: [{joint: f2_j2, radius: 0.5, side: extensor}]}
  - {name: f2_ext3, pulleys: [{joint: f2_j3, radius: 0.4, side: extensor}]}
  - name: f3_flexor
    actuator: f3_motor
    pulleys:
      - {joint: f3_j2, radius: 0.9}
      - {joint: f3_j3, radius: 0.7}
      - {joint: f3_j4, radius: 0.5}
      - {joint: f3_j5, radius: 0.4}
    stiffness: 50000
    tension_limits: [0, 80]
