name: hammer_nail_v2
scene: hammer_nail
description: >-
  Hammer Nail v1 with task-irrelevant lid moves before the second hand-over
  (supplement S9, Table S6: 18 skills).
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
  - pick(left, lid)
  - place(left, lid, table)
  - move(right, hammer)
  - regrasp(left, hammer)
  - place(left, hammer, box1)
  - pick(left, lid)
  - place(left, lid, box1)
goal:
  - {kind: struck, hammer: hammer, nail: nail, brick: brick}
  - {kind: in_box, object: hammer, box: box1}
