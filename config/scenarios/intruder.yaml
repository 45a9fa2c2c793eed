# Intruder classification (Wu et al., Section 5.2). Every key: docs/scenarios.md.
# Map legend: '.' free, '#' obstacle (red), 'G' sensitive zone S_green, 'H' hiding cell
# (yellow), 'S' start cell. Row 0 is the top (north) row.
name: intruder
map:
  - "GG......"
  - "GG.##..."
  - "...##..."
  - ".....S.."
  - ".##....."
  - ".##....."
  - ".....##."
  - ".....##H"
gamma: 0.1            # randomness of every class's moves: 0 deterministic, 1 uniform
animal_wander: 0.5    # under a1 (observe) the animal drifts to S_green with prob. 1 - animal_wander
costs: {observe: 1, alarm: 3}          # C(s, a1), C(s, a2)
thresholds: {human: 0.9, animal: 0.9}  # lambda per class
prior: {human: 0.5, animal: 0.5}       # b_hat(s_hat)
horizon: 6            # H
cost_bound: 8         # D (null: no bound)
