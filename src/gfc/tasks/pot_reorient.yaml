name: pot_reorient
scene: pot_reorient
description: >-
  Both arms grasp the pot by its handles and rotate it about the vertical to the scene's target
  angle, keeping the transform between the grippers fixed (supplement S8.2, Table S4).
skeleton:
  - pick(left, pot) || pick(right, pot)
  - move(left, pot) || move(right, pot)
goal:
  - {kind: yaw, object: pot, angle: scene}
