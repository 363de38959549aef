"""tic3-mav's test range: mock MAVLink 2 autopilots flying a kinematic model on a shared simulated clock.

- :mod:`sim.vehicle`: the kinematic model (constant speed, turn rate ≤ v/ρ, pure-pursuit waypoint following).
- :mod:`sim.mission_protocol`: the vehicle side of the MAVLink mission protocol (mission, fence, rally).
- :mod:`sim.autopilot`: one mock autopilot (heartbeat, commands, modes, telemetry, faults on purpose).
- :mod:`sim.fleet`: many autopilots on one clock (speed-up or lock-step as fast as possible), one thread.

``sim`` talks to :mod:`tic3_mav` only through MAVLink sockets and its public value types.
"""
