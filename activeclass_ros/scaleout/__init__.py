"""Scale-out: many seeded episodes as tasks, on this machine or a Dask cluster, resumable.

* :mod:`.jobs` -- what is sent to a worker: an :class:`~.jobs.EpisodeJob` (a problem, or a
  scenario reference a worker loads itself, its planner settings, a seed and an episode count,
  cut into fixed blocks of episode indices) and the :class:`~.jobs.Task` that carries whole
  blocks to a worker;
* :mod:`.cluster` -- where the tasks run: in this process, local worker processes forked from
  it, or a running Dask scheduler;
* :mod:`.evaluate` -- :func:`~.evaluate.evaluate`: the episodes of one planner, summarised;
* :mod:`.engine` -- :class:`~.engine.EpisodeRunner`: submits the tasks, streams finished
  episodes to a results file, shows progress, survives lost workers and puts the results back
  in episode order, so the result is the same for any cluster;
* :mod:`.results_file` -- the resumable JSON-lines file of finished episodes (``--out``).

``docs/scale-out.md`` describes the command line and the deployments.
"""
