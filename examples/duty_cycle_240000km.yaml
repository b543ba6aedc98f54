# Clutch-abuse duty cycle over the study's 240 000 km vehicle life (docs/sweeps.md).
#   driveline durability examples/duty_cycle_240000km.yaml --out out/durability
# The counts are assumptions for the example, not data: a real programme takes them
# from its abuse and customer-usage specifications.
name: 240 000 km life, abuse share
life_km: 240000
events:
  - label: snap-start
    scenario: snap_start
    count: 240              # assumed: one snap-start (foot slips off at 2400 r/min) per 1000 km
  - label: rolling-back drop
    scenario: rolling_back_drop
    count: 2400             # assumed: one clutch drop while rolling back on a hill per 100 km
  - label: normal launch
    scenario: snap_start
    scenario_set:           # an ordinary pull-away: 1200 r/min, clutch let in over 0.8 s
      engine_speed_rpm: 1200
      clamp_ramp_s: 0.8
      throttle: 0.5
    count: 240000           # assumed: one pull-away per km (urban share of the life)
elements: [gear_mesh, final_drive, spline_lh, spline_rh, driveshaft_lh, driveshaft_rh]
