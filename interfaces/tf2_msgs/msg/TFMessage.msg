# The message of /tf and /tf_static (tf2_msgs/msg/TFMessage, ROS 2 Jazzy): the same field, so the
# same type hash as the real package's.
geometry_msgs/TransformStamped[] transforms
