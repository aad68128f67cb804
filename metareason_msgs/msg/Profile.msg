# One performance-profile sample per decision step (topic metareason/profile).
# The fields of metareason_ros.nodes.protocol.PROFILE_FIELDS, in that order.
std_msgs/Header header
unique_identifier_msgs/UUID episode_uuid
uint64 episode_id
uint32 step
uint32 steps
float64 time_s          # steady-clock seconds since the first solution when sampled
float64 cost            # best path cost then (metres + 0.5 x radians turned)
float64 first_cost      # cost of the first solution
float64 running_time_s  # the planning budget after the first solution
