# Where does the power grasp start to slip? The can's friction against the
# gripper's box phalanges (and the table) on a grid, at two motor pull-ins.
# The pull is one value in three keyframes (the close, the wait, the lift), so
# each pull is a point that sets all three; every point is combined with every
# friction: 4 x 2 = 8 runs of the 5 s experiment, 2.5-4.5 s each here; the
# sweep takes about 15 s with 2 workers.
#
#   handpipe sweep configs/sweeps/power_grasp_friction.yaml --jobs 2
#
# Seen here: at 14 mm the grasp holds down to friction 0.4; at 18 mm (the
# experiment's own pull) it passes only at 1.0: below, the fingers end on the
# can with two links instead of three (min_contacts), and at 0.2 the can is lost.
#
# Values are in the experiment file's units (mm, deg); see its success criteria.
name: power_grasp_friction
experiment: ../experiments/power_grasp.yaml
description: "Power grasp: object friction x motor pull-in"
grid:
  experiment.scene.objects.can.friction: [0.2, 0.4, 0.7, 1.0]
points:
  - {experiment.drive.keyframes.1.pull.close: 14, experiment.drive.keyframes.2.pull.close: 14, experiment.drive.keyframes.3.pull.close: 14}
  - {experiment.drive.keyframes.1.pull.close: 18, experiment.drive.keyframes.2.pull.close: 18, experiment.drive.keyframes.3.pull.close: 18}
metrics:
  - success.passed
  - objects.can.lift_m
  - objects.can.slip_over_hold_m
  - objects.can.grasp_quality.epsilon
  - contacts.final_count
  - contacts.final_normal_force_n
  - tendons.peak_n.left_flexor
