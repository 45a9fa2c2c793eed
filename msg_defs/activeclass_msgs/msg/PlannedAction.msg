# The action chosen by the planner for the next step.
std_msgs/Header header

string target_id
# The run_id of the report this action answers (a simulator ignores other runs' actions).
string run_id
uint32 episode
uint32 step
string action
string planner
float64 value_estimate
uint32 simulations
# Seconds of wall-clock time spent planning.
float64 planning_time
# Who sent this message, and its authentication tag (last field: the tag covers the rest).
Signature signature
