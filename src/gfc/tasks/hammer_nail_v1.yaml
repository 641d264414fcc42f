name: hammer_nail_v1
scene: hammer_nail
description: >-
  Hammer Nail, then a second hand-over: the right arm gives the hammer back to the
  left arm, which puts it into box1 and covers box1 with the lid (supplement S9, Table S5:
  16 skills).
skeleton:
  - pick(left, lid)
  - place(left, lid, table)
  - pick(left, cube)
  - place(left, cube, box3)
  - pick(left, hammer)
  - move(left, hammer)
  - regrasp(right, hammer)
  - pick(left, nail)
  - move(left, nail) || move(right, hammer)
  - strike(right, hammer, nail)
  - move(right, hammer)
  - regrasp(left, hammer)
  - place(left, hammer, box1)
  - pick(left, lid)
  - place(left, lid, box1)
goal:
  - {kind: struck, hammer: hammer, nail: nail, brick: brick}
  - {kind: in_box, object: hammer, box: box1}
