# A two-digit precision hand: the human-like hand's index finger and thumb
# (same segment lengths and sizes, Buchholz et al. 1992, see human_hand.yaml),
# with the thumb mounted to oppose the index pad for tip pinches. The thumb's
# mount and the 'pinch' posture were found together by minimising, over the
# mount rotation and both fingers' joints: the misalignment of the two distal
# pads (normals opposed, both on one line), an 18 mm sphere squeezed by 4 mm
# between them, and at least 4 mm of clearance between the sphere and every
# other phalanx (pads measured: normals -0.991, clearance 2.5 mm before
# rounding to whole degrees).
name: thumb_index
units: mm
angles: deg
density: 1100
palm: {margin: 2, length: 65, thickness: 24}
fingers:
  - name: thumb
    type: thumb1
    lengths: [47.4, 37.0, 29.9]
    width: 21
    height: 18
    base: {xyz: [-24, -6, -58], rpy: [-52.3, -0.2, 180.0]}
    style: bone
  - name: index
    type: index1
    lengths: [50.1, 27.0, 18.3]
    width: 19
    height: 17
    base: {xyz: [-27, 0, 0]}
    style: bone
joint_defaults: {stiffness: 0.02, damping: 0.001}
postures:
  open: {}
  pinch:                 # pads facing across an 18 mm sphere centred at [-23.2, -88.1, 9.2] mm, squeezed by 4 mm
    thumb: [0, 0, -10, -10]
    index: [69, 3, 11, 0]
# Tendons: the human-like hand's index and thumb routings (see human_hand.yaml).
tendons:
  - {name: index_fdp, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 11}, {joint: index_j3, radius: 8}, {joint: index_j4, radius: 6.5}]}
  - {name: index_fds, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 10}, {joint: index_j3, radius: 8}]}
  - {name: index_edc, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 9, side: extensor}, {joint: index_j3, radius: 4, side: extensor}, {joint: index_j4, radius: 3, side: extensor}]}
  - {name: index_ri, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 6}, {joint: index_j2, radius: 6}, {joint: index_j3, radius: 3, side: extensor}, {joint: index_j4, radius: 2, side: extensor}]}
  - {name: index_ui, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 6}, {joint: index_j2, radius: 6, side: extensor}, {joint: index_j3, radius: 3, side: extensor}, {joint: index_j4, radius: 2, side: extensor}]}
  - {name: thumb_fpl, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j2, radius: 12}, {joint: thumb_j3, radius: 9}, {joint: thumb_j4, radius: 6}]}
  - {name: thumb_fpb, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j2, radius: 10}, {joint: thumb_j3, radius: 8}]}
  - {name: thumb_epl, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j2, radius: 10, side: extensor}, {joint: thumb_j3, radius: 8, side: extensor}, {joint: thumb_j4, radius: 5, side: extensor}]}
  - {name: thumb_apl, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j1, radius: 8}, {joint: thumb_j2, radius: 6, side: extensor}]}
  - {name: thumb_adp, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j1, radius: 8, side: extensor}, {joint: thumb_j2, radius: 4}]}
