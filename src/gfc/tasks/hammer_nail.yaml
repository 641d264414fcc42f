name: hammer_nail
scene: hammer_nail
description: >-
  Strike the nail with the hammer over the brick. The hammer lies in box1 under the lid; only
  the left arm reaches the lid, the hammer and the nail; the cube in box2 is a distraction
  (supplement S8.1, Table S3: 11 skills).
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
goal:
  - {kind: struck, hammer: hammer, nail: nail, brick: brick}
