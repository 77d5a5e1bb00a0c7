# Armature state of a brushed DC motor, as logged by carfuse (motor identification, (10)).
# A quantity that is not measured is NaN.
std_msgs/Header header
float64 voltage  # V, armature voltage
float64 current  # A, armature current
float64 velocity  # rad/s, shaft speed if known, NaN otherwise
