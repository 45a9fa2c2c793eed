# Wildlife classification (Wu et al., Section 5.3). Every key: docs/scenarios.md.
# One UAV and two animals on an N x N grid with random obstacles; each animal is a
# kangaroo with probability kangaroo_prior; four joint models differ only in O_i(z | s').
name: wildlife
grid_size: 10           # N
obstacle_density: 0.1   # probability that a cell is an obstacle
seed: 0                 # draws the obstacles, the UAV start and the animals' starts and axes
attribute: joint        # joint (4 values), animal_1 or animal_2 (kangaroo / other)
threshold: 0.9          # lambda of every value of the attribute
kangaroo_prior: 0.5     # prior probability that an animal is a kangaroo
max_accuracy: 0.95      # detection accuracy max(max_accuracy - exp(-accuracy_decay / d), 0.5)
accuracy_decay: 4.0
horizon: 20             # H
cost_bound: null        # D (every move costs 1; null: no bound)
map_file: ""            # a site's Nav2 map_server YAML (docs/field.md): its obstacles replace grid_size and obstacle_density
