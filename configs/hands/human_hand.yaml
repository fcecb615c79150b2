# A human-like five-finger hand, 50th-percentile adult male size.
#
# Segment lengths: Buchholz, Armstrong & Goldstein (1992), "Anthropometric
# data for describing the kinematics of the human hand", Ergonomics 35(3),
# 261-273: segment length as a fraction of hand length (wrist crease to the
# tip of the middle finger), times a hand length of 189 mm.
#   thumb  metacarpal 0.251  proximal 0.196  distal 0.158
#   index  proximal 0.265  middle 0.143  distal 0.097
#   middle proximal 0.277  middle 0.170  distal 0.108
#   ring   proximal 0.259  middle 0.165  distal 0.107
#   little proximal 0.206  middle 0.117  distal 0.093
# The four finger metacarpals are inside the palm (palm.length ~ index
# metacarpal, 0.374 x 189 = 71 mm, less the MCP head). Finger breadths and
# depths and the MCP positions are rounded typical values, not from that paper.
# Hand frame: z along the fingers, x from the thumb (index) side to the little
# finger, palm facing -y.
name: human_hand
units: mm
angles: deg
density: 1100            # soft tissue and bone, roughly
palm:
  margin: 2
  length: 65
  thickness: 24
fingers:
  - name: thumb
    type: thumb1         # CMC abduction + CMC, MCP, IP flexion
    lengths: [47.4, 37.0, 29.9]
    width: 21
    height: 18
    base: {xyz: [-24, -6, -58], rpy: [-25.6, -40.5, 78.7]}
    style: bone
  - name: index
    type: index1         # MCP flexion + abduction, PIP, DIP
    lengths: [50.1, 27.0, 18.3]
    width: 19
    height: 17
    base: {xyz: [-27, 0, 0]}
    style: bone
  - name: middle
    type: index1
    lengths: [52.4, 32.1, 20.4]
    width: 18
    height: 17
    base: {xyz: [-7, 0, 4]}
    style: bone
  - name: ring
    type: index1
    lengths: [49.0, 31.2, 20.2]
    width: 17
    height: 16
    base: {xyz: [12, 0, 0]}
    style: bone
  - name: little
    type: index1
    lengths: [38.9, 22.1, 17.6]
    width: 15
    height: 14
    base: {xyz: [29, 0, -12]}
    style: bone
postures:
  open: {}
  fist:
    thumb: [40, 30, 50, 60]
    index: [85, 0, 90, 70]
    middle: [85, 0, 90, 70]
    ring: [85, 0, 90, 70]
    little: [85, 0, 90, 70]
  point:
    thumb: [40, 30, 50, 60]
    middle: [85, 0, 90, 70]
    ring: [85, 0, 90, 70]
    little: [85, 0, 90, 70]
  pinch:                 # tip to tip: thumb and index tip frames within 1 mm
    thumb: [39, -9, 76, 89]
    index: [90, 19, 65, 47]
  spread:
    thumb: [60, 0, 0, 0]
    index: [0, -15, 0, 0]
    middle: [0, -5, 0, 0]
    ring: [0, 5, 0, 0]
    little: [0, 15, 0, 0]
  cylinder:
    thumb: [50, 40, 30, 20]
    index: [50, 0, 60, 40]
    middle: [50, 0, 60, 40]
    ring: [50, 0, 60, 40]
    little: [50, 0, 60, 40]
