"""Files: the project-wide rule that writing an output never destroys data (:mod:`.outputs`).

The lowest layer: it imports nothing else of the package, and every layer that writes a file
(results files, experiments, bags, the recorder, the command line) follows it.
"""
