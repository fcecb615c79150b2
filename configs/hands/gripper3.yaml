# A three-finger gripper: two fingers side by side facing a third, each a
# planar two-phalanx finger (Table I "index2"), on a flat palm plate.
# The plate is turned (palm.rpy) so its outline lies in the hand's x-y plane
# and its thickness runs along z, the fingers standing up from it.
name: gripper3
units: mm
angles: deg
density: 1250            # PLA
palm:
  margin: 6
  length: 0
  thickness: 12
  rpy: [90, 0, 0]
fingers:
  - name: left
    type: index2
    lengths: [60, 45]
    width: 20
    height: 16
    base: {xyz: [-30, 0, 6]}
    style: box
  - name: right
    type: index2
    lengths: [60, 45]
    width: 20
    height: 16
    base: {xyz: [30, 0, 6]}
    style: box
  - name: opposed
    type: index2
    lengths: [60, 45]
    width: 20
    height: 16
    base: {xyz: [0, -70, 6], rpy: [0, 0, 180]}
    style: box
postures:
  open: {}
  close:
    left: [50, 40]
    right: [50, 40]
    opposed: [50, 40]
  pinch:
    left: [30, 60]
    right: [30, 60]
    opposed: [30, 60]
