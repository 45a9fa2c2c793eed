# The paper's medical diagnosis and treatment example (Example 1, Section 5.1, eqs. (13)-(15)).
# Two diseases, three stages (s3 = late stage, unsafe), three treatments/tests a1..a3.
name: medical
description: Medical diagnosis and treatment (Wu et al., Section 5.1)
states: [s1, s2, s3]
actions: [a1, a2, a3]
initial_state: s1
costs:                       # C(s_i, a_j), eq. (14)
  s1: {a1: 2, a2: 5, a3: 0}
  s2: {a1: 6, a2: 4, a3: 0}
  s3: {a1: 7, a2: 7, a3: 0}
attributes: [disease]
models:
  - name: d1
    prior: 0.5
    attributes: {disease: "1"}
    transitions:             # T_1(a)(j, k) = T_1(s_j, a, s_k), eq. (13)
      a1: [[0.8, 0.2, 0.0], [0.7, 0.2, 0.1], [0.0, 0.0, 1.0]]
      a2: [[0.6, 0.4, 0.0], [0.2, 0.4, 0.4], [0.0, 0.0, 1.0]]
      a3: [[0.5, 0.5, 0.0], [0.1, 0.6, 0.3], [0.0, 0.0, 1.0]]
  - name: d2
    prior: 0.5
    attributes: {disease: "2"}
    transitions:             # T_2(a), eq. (13)
      a1: [[0.6, 0.4, 0.0], [0.1, 0.5, 0.4], [0.0, 0.0, 1.0]]
      a2: [[0.9, 0.1, 0.0], [0.8, 0.1, 0.1], [0.0, 0.0, 1.0]]
      a3: [[0.3, 0.7, 0.0], [0.1, 0.3, 0.6], [0.0, 0.0, 1.0]]
task:
  attribute: disease
  thresholds: {"1": 0.8, "2": 0.7}   # lambda_a
  unsafe_states: [s3]                # B_safe = {b_s | s != s3}, eq. (15)
  horizon: 6
  cost_bound: 10
