# The TetherIA Aero Hand Open (right hand), as MuJoCo Menagerie publishes it (Apache-2.0,
# models/aero_hand_open/LICENSE), imported whole: 16 joints, 20 spatial tendons through sites
# and around cylinder wraps, spring tendons, PIP = DIP and thumb MCP = IP couplings, 6 tendon
# position actuators (handpipe actuators: tendon stiffness kp, pull-in 0..l_max - l_min).
name: aero_hand
units: mm
angles: deg
model:
  mjcf: models/aero_hand_open/right_hand.xml
  palm: palm
  fingers: {thumb: th_tip, index: if_tip, middle: mf_tip, ring: rf_tip, pinky: pf_tip}
postures:
  open: {}
# The thumb abduction joint's MuJoCo position actuator (right_thumb_A_cmc_abd, kp 1 N m/rad) is
# left out by the import (handpipe drives no joint in tendon mode): this joint spring stands in
# for it, holding the thumb opposed to the fingers (90 deg: the thumb swung in front of the palm,
# its flexion curling it across toward the fingers). Damping 0.1 N m s/rad.
joints:
  right_thumb_cmc_abd: {stiffness: 1, rest: 90, damping: 0.1}
