# State of the whole chain, published by the plant each control tick.
std_msgs/Header header
uint64 tick
float64[] position              # x_i, mass positions (cm), i = 0..N-1, index N-1 is the head
float64[] velocity              # xdot_i (cm/s)
float64[] alpha                 # grip coefficient alpha_i (eq. 2.5)
float64[] friction_coefficient  # mu_i = alpha_i * l~_i (eq. 2.5)
float64[] friction_force        # s_i = mu_i * xdot_i (eq. 2.4)
float64[] length                # actual RTS lengths l_{k}, k = 0..N-2 (cm)
float64[] resting_length        # commanded resting lengths L_{k} (cm)
float64[] phase                 # theta_k of every segment for this tick, as the plant received them
string run_id             # the run this message belongs to (the run file's run_id); other runs' messages are dropped
# The body with weight (plant "mujoco") in its plane; both empty for a body on the line (the chain, the robot).
# After run_id, so that a reader of the fields above reads the recordings made before these existed.
float64[] height          # each module's lowest point above the ground plane (cm): 0 resting on flat ground
float64[] pitch           # each module's pitch (rad, positive nose up)
