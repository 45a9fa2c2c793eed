# Parameters of the simulator node (docs/ros.md). Every parameter is read-only after start;
# override one with --ros-args -p name:=value; a name that is not a parameter below is refused.
/**/simulator:  # any namespace (-r __ns:=/r1, the launch file's namespace:=r1)
  ros__parameters:
    scenario: intruder      # medical | intruder | wildlife (ignored when model_path is set)
    model_path: ""          # a YAML model file (docs/model_format.md); empty: the scenario
    # overrides: ["gamma=0.2"]     # scenario settings, like `activeclass solve --set`
    n_targets: 1            # targets t0 .. t<n-1>, each with its own true model
    # target_ids: ["alpha", "bravo"]   # explicit ids instead of n_targets
    true_model: ""          # e.g. human; empty: drawn from the prior per target and episode
    seed: 0
    mode: lockstep          # lockstep: one step per action | timer: one step per step_period
    step_period: 0.5        # seconds (timer mode)
    default_action: ""      # timer mode, when no action arrived in time; empty: the first action
    max_steps: 0            # the world ends an episode after this many steps; 0: the scenario's H
    auto_episodes: 0        # episodes started without the reset service; 0: only by service
    min_subscribers: 1      # observation subscribers to wait for before an episode's first reports
    resend_timeout: 2.0     # seconds without an answer before a target's last report is sent again; 0: never
    autostart: true         # configure and activate at start; false: wait for `ros2 lifecycle set`
