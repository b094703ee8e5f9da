# Shear (friction) sensed by one segment: s_i of eq. 2.4 for the mass that feeds oscillator k.
std_msgs/Header header
uint32 segment           # segment index k
uint64 tick              # control tick this reading is for
float64 shear            # s (g cm s^-2); positive when the mass slides forward (head direction)
string run_id             # the run this message belongs to (the run file's run_id); other runs' messages are dropped
