name: hammer_nail_v3
scene: hammer_nail
description: >-
  Hammer Nail v2 with more task-irrelevant skills (supplement S9, Table S7: 20 skills). The
  cube is first set down on the table, where the right arm picks it up again while the left
  holds the hammer after the second hand-over: where the left arm puts the cube (step 4)
  decides whether the right arm can reach it (step 16), a dependency across twelve steps.
skeleton:
  - pick(left, lid)
  - place(left, lid, table)
  - pick(left, cube)
  - place(left, cube, table)
  - pick(left, hammer)
  - move(left, hammer)
  - regrasp(right, hammer)
  - pick(left, nail)
  - move(left, nail) || move(right, hammer)
  - strike(right, hammer, nail)
  - pick(left, lid)
  - place(left, lid, table)
  - move(right, hammer)
  - regrasp(left, hammer)
  - pick(right, cube)
  - place(right, cube, table)
  - place(left, hammer, box1)
  - pick(left, lid)
  - place(left, lid, box1)
goal:
  - {kind: struck, hammer: hammer, nail: nail, brick: brick}
  - {kind: in_box, object: hammer, box: box1}
