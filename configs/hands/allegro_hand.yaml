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
