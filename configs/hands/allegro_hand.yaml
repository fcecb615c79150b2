# The Wonik Allegro Hand (right), as dex-urdf publishes it (BSD-3-Clause,
# models/allegro_hand/LICENSE), imported from its URDF: 16 revolute joints on four
# fingers, OBJ visual meshes, box collision shapes. 13 of its link inertias break
# the triangle inequality (A + B < C: no real body, MuJoCo refuses them); they are
# balanced here as MuJoCo's balanceinertia does, each with a note in build.json.
# Joint names are the file's made handpipe names: joint_0.0 -> joint_0_0.
name: allegro_hand
units: mm
angles: deg
model:
  urdf: models/allegro_hand/allegro_hand_right.urdf
  palm: base_link
  fingers: {index: link_3_0_tip, middle: link_7_0_tip, ring: link_11_0_tip, thumb: link_15_0_tip}
  balance_inertia: true
joint_defaults: {damping: 0.02}
postures:
  open: {}
  # Joint order per finger: abduction, then the three flexions (thumb: joint_12_0 swings it in
  # front of the palm, joint_13_0 turns it, joint_14_0 and joint_15_0 flex it); degrees, inside
  # the URDF's limits (e.g. joint_12_0 0.263..1.396 rad = 15.1..80 deg).
  fist: {index: [0, 85, 90, 80], middle: [0, 85, 90, 80], ring: [0, 85, 90, 80], thumb: [75, 20, 30, 30]}
  # Thumb and index tip to tip: the tips' pads (about 12 mm round) 25.5 mm apart centre to centre,
  # about 1.5 mm from touching; middle and ring lightly curled out of the way.
  pinch: {index: [10, 65, 43, 18], middle: [0, 20, 20, 20], ring: [0, 20, 20, 20], thumb: [54, 17.5, 40, 15]}
  # A tripod round a 40 mm sphere centred 97.3, 29.6, 23.3 mm from base_link (in front of the
  # palm): index and middle tips from above, the thumb from below, each tip 27-30 mm from the
  # centre (the sphere's 20 mm plus a 12 mm pad, less a 2-5 mm squeeze); found by optimisation.
  tripod: {index: [-6, 51, 30, 19], middle: [8.5, 37, 50, 32], ring: [0, 30, 30, 30], thumb: [61, 30, 55.5, 10.5]}
