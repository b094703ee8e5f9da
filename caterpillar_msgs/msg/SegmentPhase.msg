# Phase of one segment oscillator (eq. 2.6), published by segment node k.
# Segment k (0-based, k = 0..N-2) is the RTS between masses k and k+1; the paper's oscillator i+1/2 is segment i-1.
std_msgs/Header header   # stamp: the (simulated) time of the tick this phase belongs to
uint32 segment           # segment index k
uint64 tick              # control tick the phase was computed for
float64 theta            # phase theta in [0, 2 pi) (rad)
float64 resting_length   # target resting length L(theta) of this segment's RTS (cm), eq. 2.2 or 3.1
string run_id             # the run this message belongs to (the run file's run_id); other runs' messages are dropped
