# Belief over the candidate models and the marginal of the classified attribute.
string STATUS_OK="ok"
string STATUS_REJECTED="rejected"
string STATUS_TERMINAL="terminal"

std_msgs/Header header

string target_id
uint32 episode
uint32 step
# Parallel arrays: probabilities[i] is the belief in model_names[i].
string[] model_names
float64[] probabilities
# Marginal over the values of `attribute`: marginals[i] belongs to values[i].
string attribute
string[] values
float64[] marginals
float64[] thresholds
float64 accumulated_cost
float64 cost_bound
uint32 horizon
# One of the STATUS_* constants.
string status
string status_detail
# Who sent this message, and its authentication tag (last field: the tag covers the rest).
Signature signature
