# The paper's own hand: the three fingers of its Figure 5 (index1 [3 3 2],
# index2 [5 4 2], index3 [3 3 4 2], bases translated along x by -2 and +2)
# plus a thumb1, on one generated palm. The paper gives no unit; we read cm.
name: paper_hand
units: cm
angles: deg
fingers:
  - name: f1
    type: index1
    lengths: [3, 3, 2]
    base: {xyz: [-2, 0, 0]}
  - name: f2
    type: index2
    lengths: [5, 4, 2]
    base: {xyz: [2, 0, 0]}
  - name: f3
    type: index3
    lengths: [3, 3, 4, 2]
  - name: thumb
    type: thumb1
    lengths: [3, 2.5, 2]
    base: {xyz: [-3.5, 0, -3.5], rpy: [0, -50, 90]}
    style: box
palm:
  margin: 0.3
  length: 6
postures:
  # Figure 5 sets f(1).CurrentJoints = [pi/6 0 pi/6 pi/6].
  figure5: {f1: [30, 0, 30, 30]}
  open: {}
  curl: {f1: [45, 0, 60, 45], f2: [45, 60, 45], f3: [0, 40, 60, 45, 30], thumb: [30, 30, 40, 30]}
  spread: {f1: [10, -15, 10, 10], f3: [15, 20, 10, 10, 10], thumb: [60, 0, 10, 10]}
