# Where does the Aero hand's power grasp start to slip? The can's friction on a grid,
# at two finger pull-ins (index, middle and ring flexors; the pinky and thumb as in the
# experiment). A pull is one value in three keyframes (the close, the wait, the lift):
# 4 frictions x 2 pulls = 8 runs of the 5 s experiment on the imported MJCF hand.
#
#   handpipe sweep configs/sweeps/aero_grasp_friction.yaml --jobs 2
#
# Seen here (2026-12-21, 45 s with 2 workers on this project's 2-core machine): at friction
# 0.3 and 1.0 the can rises 43-51 mm with both pulls, slipping under 0.1 mm; at 0.2 it slides
# down during the lift (25 mm of the 50 with the 30 mm pull, 3 mm with 25 mm); at 0.1 it stays
# on the table (the index flexor then pulling 35 N at 30 mm).
#
# Values are in the experiment file's units (mm, deg); see its success criteria.
name: aero_grasp_friction
experiment: ../experiments/aero_power_grasp.yaml
description: "Aero power grasp: object friction x finger pull-in"
grid:
  experiment.scene.objects.can.friction: [0.1, 0.2, 0.3, 1.0]
points:
  - {experiment.drive.keyframes.2.pull.right_index_a_tendon: 25, experiment.drive.keyframes.3.pull.right_index_a_tendon: 25, experiment.drive.keyframes.4.pull.right_index_a_tendon: 25,
     experiment.drive.keyframes.2.pull.right_middle_a_tendon: 25, experiment.drive.keyframes.3.pull.right_middle_a_tendon: 25, experiment.drive.keyframes.4.pull.right_middle_a_tendon: 25,
     experiment.drive.keyframes.2.pull.right_ring_a_tendon: 25, experiment.drive.keyframes.3.pull.right_ring_a_tendon: 25, experiment.drive.keyframes.4.pull.right_ring_a_tendon: 25}
  - {experiment.drive.keyframes.2.pull.right_index_a_tendon: 30, experiment.drive.keyframes.3.pull.right_index_a_tendon: 30, experiment.drive.keyframes.4.pull.right_index_a_tendon: 30,
     experiment.drive.keyframes.2.pull.right_middle_a_tendon: 30, experiment.drive.keyframes.3.pull.right_middle_a_tendon: 30, experiment.drive.keyframes.4.pull.right_middle_a_tendon: 30,
     experiment.drive.keyframes.2.pull.right_ring_a_tendon: 30, experiment.drive.keyframes.3.pull.right_ring_a_tendon: 30, experiment.drive.keyframes.4.pull.right_ring_a_tendon: 30}
metrics:
  - success.passed
  - objects.can.lift_m
  - objects.can.slip_over_hold_m
  - contacts.final_count
  - tendons.peak_n.if_tendon0
