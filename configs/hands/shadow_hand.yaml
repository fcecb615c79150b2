# The Shadow Dexterous Hand, as Gymnasium-Robotics publishes it for the OpenAI tasks
# (Apache-2.0, models/shadow_hand/LICENSE.md), imported from its MJCF: 22 finger and
# thumb joints below the palm (the two wrist joints above it are left out), STL meshes,
# the J1/J2 couplings of each finger (fixed tendons held to a constant length) as
# couplings. Its actuators drive joints directly: use it in joint mode.
# Names are the file's made handpipe names: robot0:FFJ3 -> robot0_ffj3.
name: shadow_hand
units: mm
angles: deg
model:
  mjcf: models/shadow_hand/hand/reach.xml
  palm: robot0_palm
  fingers:
    thumb: robot0_s_thtip
    index: robot0_s_fftip
    middle: robot0_s_mftip
    ring: robot0_s_rftip
    little: robot0_s_lftip
postures:
  open: {}
