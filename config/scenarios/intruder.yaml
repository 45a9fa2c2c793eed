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
# A site's Nav2 map instead of `map` (docs/field.md): a map_server YAML file (PGM or PNG image); its
# resolution and origin are then the georeference. With it, give the special cells below.
map_file: ""
sensitive: null       # S_green: {cells: [[row, col], ...]} or {polygon: [[x, y], ...]} (metres); null: the 'G's
hiding: null          # {cell: [row, col]} or {point: [x, y]}; null: the 'H'
start: null           # {cell: [row, col]} or {point: [x, y]}; null: the 'S'
