# The 4-segment robot of section 3 as a body with weight (MuJoCo), crawling: every proleg grips.
# ROS 2 parameters file: the same keys are the parameters of the nodes. Units: g, cm, s.
# The chain's keys are those of robot_crawling.yaml; the body's are in docs/guides/mujoco.md. The paper
# gives the robot's parts but neither its masses nor its dimensions in the model's units, so the
# body keeps the model's lengths and springs (table 1) and sets what the robot has that the chain
# has not: motor modules too heavy for a segment to lift (the paper: the robot cannot lift the
# middle of its body), arcs that let a contracted segment lift its prolegs, and smooth tape.
/**:
  ros__parameters:
    name: robot_body_crawling
    plant: mujoco
    masses: 5             # N masses, N - 1 segments (one oscillator, one node each)
    layout: robot_crawling
    p: 10.0               # alpha_i = p on legged masses (section 2.5)
    m: 0.01               # g: the soft body's share of a module, light enough to lift itself
    motor_mass: 1.0       # g: each module's motor, 100 times the soft body; no segment lifts it
    module_radius: 0.1    # cm
    bending_stiffness: 10.0
    bending_damping: 0.1
    arch: 1.0             # rad per unit contraction: the arcs lift a contracted segment's prolegs
    belly_grip: 1.0       # alpha of a taped proleg on the ground: a tenth of a gripping leg's
    k: 100.0              # g cm s^-2 per cm
    c: 1.0
    L_bar: 0.5            # cm
    A: 0.3
    omega: 3.14           # rad/s
    epsilon: 0.2
    sigma: 0.2
    waveform: robot
    feedback: rescaled    # sigma * feedback_scale, which reproduces fig. 4; or "printed" (table 1's sigma)
    feedback_scale: 6.0   # sigma multiplier of the "rescaled" reading
    shear_source: rear    # segment k senses mass k (eq. 2.7)
    dt: 0.001             # physics step (s)
    control_dt: 0.01      # control tick (s), 100 Hz
    integrator: rk4
    initial_phase: random
    duration: 60.0
    seed: 0
