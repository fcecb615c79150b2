# Where does the power grasp start to slip? The can's friction against the
# gripper's box phalanges (and the table) on a grid, at two motor pull-ins.
# The pull is one value in three keyframes (the close, the wait, the lift), so
# each pull is a point that sets all three; every point is combined with every
# friction: 5 x 2 = 10 runs of the 5 s experiment; the sweep takes about 80 s
# with 2 workers on this project's 2-core machine.
#
#   handpipe sweep configs/sweeps/power_grasp_friction.yaml --jobs 2
#
# Seen here (compliant contacts, 2026-12-16): at both pulls the three fingers
# squeeze the can with 20-40 N and the grasp holds down to friction 0.05 (lift
# 60 mm, no slip over the hold); at 0.02 the squeeze pushes the can out and it
# is lost. (With rigid contacts, before the physics checks, the 18 mm pull
# passed only at 1.0: its contact forces were solver artefacts.)
#
# Values are in the experiment file's units (mm, deg); see its success criteria.
name: power_grasp_friction
experiment: ../experiments/power_grasp.yaml
description: "Power grasp: object friction x motor pull-in"
grid:
  experiment.scene.objects.can.friction: [0.02, 0.05, 0.1, 0.4, 1.0]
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
