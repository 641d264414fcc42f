# Two Gaussian skills sharing s1, an observed start, one quadratic spatial factor.
nodes:
  s0:
    dim: 2
    observed: [0.137, -0.23]
  sa0: {dim: 1}
  s1: {dim: 2}
  sa1: {dim: 1}
  s2: {dim: 2}
temporal:
- name: sstep0
  nodes: [s0, sa0, s1]
  model:
    kind: gaussian
    mean: [0.44, 0.039, 0.781, -0.258, -0.757]
    cov:
    - [0.157, -0.051, 0.128, -0.07, -0.02]
    - [-0.051, 0.293, -0.152, -0.129, -0.02]
    - [0.128, -0.152, 0.44, -0.076, 0.089]
    - [-0.07, -0.129, -0.076, 0.264, 0.014]
    - [-0.02, -0.02, 0.089, 0.014, 0.217]
- name: sstep1
  nodes: [s1, sa1, s2]
  model:
    kind: gaussian
    mean: [-0.541, -0.886, 0.864, -0.256, -0.571]
    cov:
    - [0.297, 0.076, -0.207, 0.281, 0.121]
    - [0.076, 0.171, 0.103, 0.191, 0.122]
    - [-0.207, 0.103, 0.543, 0.015, -0.077]
    - [0.281, 0.191, 0.015, 0.555, 0.328]
    - [0.121, 0.122, -0.077, 0.328, 0.495]
spatial:
- kind: quadratic
  name: keep
  nodes: [s1, s2]
  offset: [-0.385, 0.229]
  weight: 4.0
