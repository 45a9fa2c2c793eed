"""The online classification loop without ROS: reports, simulated targets, per-target tracking.

* :mod:`.interface` -- the names of the ROS interface (topics, service, message types);
* :mod:`.reports` -- the report format between simulator and classifier, and its validation;
* :mod:`.simulation` -- simulated targets and episodes (what the simulator node plays);
* :mod:`.tracking` -- per-target beliefs and receding-horizon planning (what the classifier runs);
* :mod:`.deadlines` -- which target the classifier plans next, and until when;
* :mod:`.planning_loop` -- the classifier's scheduler: inbox, updates, planning, expiry, retuning;
* :mod:`.sequence_gaps` -- the messages a subscriber never got, from the publishers' sequence numbers;
* :mod:`.episode_log` -- what an evaluator sees of a run (the demo's summary).
"""
