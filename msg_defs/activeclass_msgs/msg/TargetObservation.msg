# What the simulator / sensor reports about one target at one step.
std_msgs/Header header

string target_id
string scenario
# The simulator run that sent this report: a new value each time a simulator starts, so a
# restarted simulator is recognised (docs/ros.md, "Protocol").
string run_id
uint32 episode
uint32 step
# State name as in the model.
string state
# Grid cell; -1 when the state is not a grid cell.
int32 row
int32 col
geometry_msgs/Point position
# The sensor (UAV) position; zeros if there is none.
geometry_msgs/Point sensor_position
# Name of the extra observation symbol z; empty if none.
string observation
TypeDetection[] detections
string last_action
bool terminal
# Who sent this message, and its authentication tag (last field: the tag covers the rest).
Signature signature
