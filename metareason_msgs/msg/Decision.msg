# The meta-reasoner's decision for one profile step (topic metareason/stop).
# The fields of metareason_ros.nodes.protocol.DECISION_FIELDS, in that order.
std_msgs/Header header
unique_identifier_msgs/UUID episode_uuid
uint64 episode_id
uint32 step
bool stop                  # true: stop the planner now; false: continue
float64 q                  # normalised quality the policy saw (floored to 1/Q)
float64 utility            # U = w q - (1 - w) step / steps
float64 predicted_optimum  # the normaliser's predicted optimal cost (NaN if none)
