"""Recordings of activeclass runs: ROS 2 MCAP bags, written and read without a ROS graph.

* :mod:`.schemas` -- ``ros2msg`` message definitions from the installed ``.msg`` files;
* :mod:`.metadata` -- the run metadata record that makes a bag self-describing;
* :mod:`.writer` -- the crash-tolerant writer (small chunks, periodic flush);
* :mod:`.reader` -- the reader that tolerates a truncated tail;
* :mod:`.recovery` -- ``activeclass bag info|recover``;
* :mod:`.playback` -- the timing of republishing (the ``bag_player`` node);
* :mod:`.replay` -- offline re-classification of recorded observations.

Only :mod:`activeclass_ros.nodes.recorder_node` and :mod:`~activeclass_ros.nodes.bag_player_node`
touch ROS.
"""

from .errors import BagError
from .metadata import RunMetadata
from .reader import Bag, BagChannel, BagMessage, read_bag
from .writer import BagWriter

__all__ = ["Bag", "BagChannel", "BagError", "BagMessage", "BagWriter", "RunMetadata", "read_bag"]
