# A commanded flight from the floor (quadnn sim --mission, make run): arm, take off to 1 m,
# fly the scenario's trajectory for 30 s, land, disarm. Steps run in order, each once the
# previous one has reached its phase (quadnn_core/control/mission.py); `phases` overrides the
# limits of quadnn_core/control/phases.py PhaseParams (NED, SI); `airframe` is merged over the
# scenario's simulated airframe by `quadnn sim --mission` (the floor a mission is flown over).
steps:
  - {do: wait, seconds: 0.5}      # s: a velocity estimate first
  - {do: arm}
  - {do: wait, seconds: 0.5}
  - {do: takeoff, height: 1.0}    # m above the floor
  - {do: wait, seconds: 2.0}
  - {do: track, trajectory: clelia, duration: 30.0}   # s
  - {do: wait, seconds: 1.0}
  - {do: land}
phases:
  takeoff_speed: 0.5              # m/s
  land_speed: 0.2                 # m/s
airframe:
  ground:
    form: thrust_scaled           # the ground effect's lift in proportion to the thrust (docs/design.md 4)
