# One heartbeat of a bond (bond/msg/Status, ROS 2 Jazzy): the same fields, so the same type
# hash as the real package's.
std_msgs/Header header
string id           # the bond's id (Nav2: the managed node's name)
string instance_id  # unique per end of the bond
bool active         # false: this end is breaking the bond

# each end's timing, sent along to make mismatches visible
float32 heartbeat_timeout
float32 heartbeat_period
