"""rerun visualisation of activeclass runs: from a bag (``activeclass view``) or live.

* :mod:`.scene` -- the map of a grid problem;
* :mod:`.rerun_log` -- messages to rerun entities, sent in columns;
* :mod:`.blueprint` -- the viewer layout;
* :mod:`.convert` -- bag to recording / ``.rrd``;
* :mod:`.live` -- the classifier's live logger;
* :mod:`.screenshot` -- headless screenshots (docs, tests);
* :mod:`.viewer` -- starting viewers that listen on the loopback interface only.
"""
