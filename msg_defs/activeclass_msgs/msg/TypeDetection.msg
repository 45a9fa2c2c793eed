# One animal-type detection reported by the sensor at this step.
std_msgs/Header header

string animal_id
string observed_type
float64 distance
bool line_of_sight
geometry_msgs/Point position
