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
  pinch:                 # tip to tip, pads facing: thumb and index tip frames within 1 mm
    thumb: [-20, -10, 82, -10]
    index: [26, 20, 71, 90]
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

# Tendons, as constant moment arms (pulley routing), in mm.
# Index-finger flexor values follow An, Ueba, Chao, Cooney & Linscheid (1983),
# "Tendon excursion and moment arm of index finger muscles", J. Biomech.
# 16(6):419-425, at the ranges quoted for FDP: about 6.5 mm at the DIP, 8-10 mm
# at the PIP, 10-12 mm at the MCP. The extensor (EDC) and the intrinsic
# (interosseous) values are rounded from the same study's ranges and chosen so
# that the five tendons of each finger form an n+1 routing with a strictly
# positive null vector (handpipe build reports each finger fully controllable).
# The interossei flex the MCP, abduct/adduct it and, through the lateral bands,
# extend the PIP and DIP. The other fingers reuse the index values (a
# simplification). Thumb values are plausible magnitudes, not from a data set.
# Tendons are elastic (30 N/mm), each with its own actuator.
joint_defaults: {stiffness: 0.02, damping: 0.001}
tendons:
  - {name: index_fdp, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 11}, {joint: index_j3, radius: 8}, {joint: index_j4, radius: 6.5}]}
  - {name: index_fds, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 10}, {joint: index_j3, radius: 8}]}
  - {name: index_edc, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 9, side: extensor}, {joint: index_j3, radius: 4, side: extensor}, {joint: index_j4, radius: 3, side: extensor}]}
  - {name: index_ri, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 6}, {joint: index_j2, radius: 6}, {joint: index_j3, radius: 3, side: extensor}, {joint: index_j4, radius: 2, side: extensor}]}
  - {name: index_ui, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: index_j1, radius: 6}, {joint: index_j2, radius: 6, side: extensor}, {joint: index_j3, radius: 3, side: extensor}, {joint: index_j4, radius: 2, side: extensor}]}
  - {name: middle_fdp, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: middle_j1, radius: 11}, {joint: middle_j3, radius: 8}, {joint: middle_j4, radius: 6.5}]}
  - {name: middle_fds, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: middle_j1, radius: 10}, {joint: middle_j3, radius: 8}]}
  - {name: middle_edc, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: middle_j1, radius: 9, side: extensor}, {joint: middle_j3, radius: 4, side: extensor}, {joint: middle_j4, radius: 3, side: extensor}]}
  - {name: middle_ri, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: middle_j1, radius: 6}, {joint: middle_j2, radius: 6}, {joint: middle_j3, radius: 3, side: extensor}, {joint: middle_j4, radius: 2, side: extensor}]}
  - {name: middle_ui, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: middle_j1, radius: 6}, {joint: middle_j2, radius: 6, side: extensor}, {joint: middle_j3, radius: 3, side: extensor}, {joint: middle_j4, radius: 2, side: extensor}]}
  - {name: ring_fdp, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: ring_j1, radius: 11}, {joint: ring_j3, radius: 8}, {joint: ring_j4, radius: 6.5}]}
  - {name: ring_fds, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: ring_j1, radius: 10}, {joint: ring_j3, radius: 8}]}
  - {name: ring_edc, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: ring_j1, radius: 9, side: extensor}, {joint: ring_j3, radius: 4, side: extensor}, {joint: ring_j4, radius: 3, side: extensor}]}
  - {name: ring_ri, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: ring_j1, radius: 6}, {joint: ring_j2, radius: 6}, {joint: ring_j3, radius: 3, side: extensor}, {joint: ring_j4, radius: 2, side: extensor}]}
  - {name: ring_ui, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: ring_j1, radius: 6}, {joint: ring_j2, radius: 6, side: extensor}, {joint: ring_j3, radius: 3, side: extensor}, {joint: ring_j4, radius: 2, side: extensor}]}
  - {name: little_fdp, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: little_j1, radius: 11}, {joint: little_j3, radius: 8}, {joint: little_j4, radius: 6.5}]}
  - {name: little_fds, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: little_j1, radius: 10}, {joint: little_j3, radius: 8}]}
  - {name: little_edc, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: little_j1, radius: 9, side: extensor}, {joint: little_j3, radius: 4, side: extensor}, {joint: little_j4, radius: 3, side: extensor}]}
  - {name: little_ri, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: little_j1, radius: 6}, {joint: little_j2, radius: 6}, {joint: little_j3, radius: 3, side: extensor}, {joint: little_j4, radius: 2, side: extensor}]}
  - {name: little_ui, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: little_j1, radius: 6}, {joint: little_j2, radius: 6, side: extensor}, {joint: little_j3, radius: 3, side: extensor}, {joint: little_j4, radius: 2, side: extensor}]}
  - {name: thumb_fpl, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j2, radius: 12}, {joint: thumb_j3, radius: 9}, {joint: thumb_j4, radius: 6}]}
  - {name: thumb_fpb, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j2, radius: 10}, {joint: thumb_j3, radius: 8}]}
  - {name: thumb_epl, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j2, radius: 10, side: extensor}, {joint: thumb_j3, radius: 8, side: extensor}, {joint: thumb_j4, radius: 5, side: extensor}]}
  - {name: thumb_apl, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j1, radius: 8}, {joint: thumb_j2, radius: 6, side: extensor}]}
  - {name: thumb_adp, stiffness: 30000, tension_limits: [0, 200], pulleys: [{joint: thumb_j1, radius: 8, side: extensor}, {joint: thumb_j2, radius: 4}]}
