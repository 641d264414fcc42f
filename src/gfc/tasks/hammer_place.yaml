name: hammer_place
scene: hammer_place
description: >-
  Put the hammer into the box. The left arm reaches the hammer but not the box, so it hands
  the hammer over to the right arm, which places it (supplement S4, Figure S1).
skeleton:
  - pick(left, hammer)
  - move(left, hammer)
  - regrasp(right, hammer)
  - place(right, hammer, box)
goal:
  - {kind: in_box, object: hammer, box: box}
