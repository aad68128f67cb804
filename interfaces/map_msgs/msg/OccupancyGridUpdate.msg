# A rectangular patch of an OccupancyGrid (map_msgs/msg/OccupancyGridUpdate, ROS 2 Jazzy): the
# same fields, so the same type hash as the real package's. Nav2's costmaps publish it on
# <costmap>/costmap_updates when always_send_full_costmap is false.
std_msgs/Header header
int32 x
int32 y
uint32 width
uint32 height
int8[] data
