# Commanded rotor thrusts. Element k is propelling module k+1.
std_msgs/Header header   # stamp: the control tick this command is for
float64[] thrust         # N, newtons, each within the module's [0, max_thrust]
