# Parameters of the recorder node (docs/recording.md). Every parameter is read-only after start;
# override one with --ros-args -p name:=value (a name not below is refused). `activeclass demo --record BAG` sets them all.
/**/recorder:  # any namespace (-r __ns:=/r1, the launch file's namespace:=r1)
  ros__parameters:
    output: activeclass.mcap  # the MCAP bag to write (overwritten)
    scenario: intruder      # the recorded run's scenario (its configuration goes into the bag)
    model_path: ""          # a YAML model file instead of the scenario
    # overrides: ["gamma=0.2"]     # the run's scenario/task overrides, like `activeclass solve --set`
    planner: ""             # the classifier's planner (metadata only)
    seed: 0                 # the run's seed (metadata only)
    # run_parameters: ["samples=1000", "deadline=0.1"]   # further settings of the run (metadata only)
    flush_interval: 0.5     # seconds between flushes: at most this much is lost if the recorder is killed
