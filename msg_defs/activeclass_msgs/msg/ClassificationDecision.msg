# The end of an episode: the classification (if any) and why it ended.
uint8 CLASSIFIED=0
uint8 UNSAFE=1
uint8 COST_EXHAUSTED=2
uint8 HORIZON_REACHED=3
# Cut short before the belief could end it (the simulator restarted, the classifier lost the
# episode, the world stopped early, no report arrived in time): detail says why.
uint8 ABORTED=4

std_msgs/Header header

string target_id
# The run_id of the reports of this episode.
string run_id
uint32 episode
string attribute
# Empty if not classified.
string value
float64 confidence
uint32 steps
float64 cost
# One of the constants above; outcome_name is its name (e.g. "CLASSIFIED").
uint8 outcome
string outcome_name
# Why the episode ended, in words (empty when the outcome says it all).
string detail
