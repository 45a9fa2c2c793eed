# One position of one target from an outside tracker: the classifier's input in position mode
# (parameter input:=position, docs/field.md).  Each message is one step of the target's model.
# header.stamp: the measurement time; header.frame_id: the frame of position, which must be the
# classifier's map_frame (REP 105 "map": x east, y north, metres; the classifier has no tf2).
std_msgs/Header header

# The tracker's id of the target (1 to 64 printable characters): one classification per id.
string target_id
# Where the target is, in header.frame_id (metres; z is not used).
geometry_msgs/Point position
# Row-major 3x3 covariance of position (m^2), as in geometry_msgs/PoseWithCovariance; all zeros:
# not known.  Recorded with the position; the cell is the one that contains position.
float64[9] covariance
