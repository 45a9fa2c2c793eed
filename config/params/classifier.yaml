# Parameters of the classifier node (docs/ros.md). planner, samples, deadline, thresholds and the
# planner options (exploration, estimator, backup, keep_statistics) can be changed at runtime (`ros2 param set
# classifier samples 500`: from the next decision); the others are read-only after start.
# Override one with --ros-args -p name:=value (doubles need a decimal point: 0.2, not 1); a name
# that is not a parameter below is refused.
/**/classifier:  # any namespace (-r __ns:=/r1, the launch file's namespace:=r1)
  ros__parameters:
    scenario: intruder      # medical | intruder | wildlife (ignored when model_path is set)
    model_path: ""          # a YAML model file (docs/model_format.md); empty: the scenario
    # overrides: ["gamma=0.2"]     # scenario settings, like `activeclass solve --set`
    planner: mcts           # exact | ams | mcts | heuristic
    samples: 1000           # MCTS simulations / CB-AMS samples per decision
    deadline: 0.1           # seconds per step, observation received -> action published; 0: none
    # thresholds: [0.9]     # lambda: one for every value, or one per value; unset: the scenario's
    horizon: -1             # H; -1: the scenario's
    cost_bound: -1.0        # D (.inf: none); -1: the scenario's
    seed: 0                 # planner seed (each target's planner derives its own)
    exploration: 1.0        # UCB1 exploration constant of ams/mcts (1: the paper's)
    estimator: max          # CB-AMS: max | paper | backup (docs/planners.md)
    backup: bellman         # MCTS: bellman | mean (docs/planners.md)
    keep_statistics: true   # MCTS: keep the node statistics across episodes (warm first decisions)
    # target_ids: ["t0", "t1"]     # accepted targets; unset: any target announced at step 0
    max_targets: 100        # targets tracked at once (a planner each); a decided one is evicted for a new one
    shard_index: 0          # this classifier's share of the targets (0 .. shard_count - 1)
    shard_count: 1          # classifiers splitting the targets by a stable hash of their ids; 1: all
    session_timeout: 30.0   # seconds without a report before an open episode ends ABORTED; 0: never
    rerun: ""               # live rerun logging: "" off | spawn | rerun+http://127.0.0.1:9876/proxy | run.rrd
    input: report           # report: the simulator's step reports | position: a tracker's positions (docs/field.md)
    map_frame: map          # frame of the positions and of the classifier's markers (x east, y north, metres)
    map_resolution: 1.0     # metres per cell (a map_file's own resolution and origin win)
    map_origin: [0.0, 0.0]  # [x, y] of the grid's lower-left corner in map_frame (row 0 is the northern row)
    point_target_id: target # position mode: the id of the points on activeclass/point (PointStamped)
    mismatch_limit: 3       # position mode: steps impossible under every model that end an episode MODEL_MISMATCH
    position_qos: reliable  # position mode: reliable | best_effort (a sensor-data publisher)
    autostart: true         # configure and activate at start; false: wait for `ros2 lifecycle set`
