name: pour_cup
scene: pour_cup
description: >-
  The left arm picks the pink mug and the right arm the green mug; both move so that the pink
  mug can be poured into the green one (supplement S7, Figure S6).
skeleton:
  - pick(left, mug_pink) || pick(right, mug_green)
  - move(left, mug_pink) || move(right, mug_green)
  - pour(left, mug_pink, mug_green)
goal:
  - {kind: poured, source: mug_pink, target: mug_green}
