# The true model of a target in an episode (for evaluation only).
std_msgs/Header header

string target_id
uint32 episode
string model_name
# Parallel arrays: attribute_values[i] is the value of attribute_names[i].
string[] attribute_names
string[] attribute_values
# Who sent this message, and its authentication tag (last field: the tag covers the rest).
Signature signature
