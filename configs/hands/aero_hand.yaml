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
