# Built-in finger types: Table I of the paper ("Default Kinematic Models"),
# standard DH per its eq. (1): T(i) = T(i-1) Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
# `head` rows are used once; `repeat` is appended for each remaining phalanx,
# which is how a type extends to any number of phalanges. Angles in degrees.
# Default limits: flexion -10..90, abduction -20..20 (human-like ranges, coarse).
angles: deg
finger_types:
  index1:
    description: "Index 1 (Table I), 2-DOF MCP (flexion then abduction) + one flexion joint per further phalanx; 4 DOF with 3 phalanges"
    head:
      - {a: 0, alpha: 90, motion: flexion, limits: [-10, 90]}
      - {a: L1, alpha: -90, motion: abduction, limits: [-20, 20]}
    repeat: {a: L, alpha: 0, motion: flexion, limits: [0, 90]}
  index2:
    description: "Index 2 (Table I), planar: one flexion joint per phalanx; 3 DOF with 3 phalanges"
    repeat: {a: L, alpha: 0, motion: flexion, limits: [0, 90]}
  index3:
    description: "Index 3 (Table I), abduction at the base, then one flexion joint per phalanx; 4 DOF with 3 phalanges"
    head:
      - {a: 0, alpha: -90, motion: abduction, limits: [-20, 20]}
    repeat: {a: L, alpha: 0, motion: flexion, limits: [0, 90]}
  thumb1:
    description: "Thumb 1 (Table I), abduction at the base, then one flexion joint per phalanx; 4 DOF with 3 phalanges"
    head:
      - {a: 0, alpha: 90, motion: abduction, limits: [-30, 60]}
    repeat: {a: L, alpha: 0, motion: flexion, limits: [-10, 90]}
