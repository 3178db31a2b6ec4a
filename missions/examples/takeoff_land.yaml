# The smallest mission: take off to 0.7 m, hover 5 s, land. A first flight with a new
# vehicle or sensor setup. Timeline: take-off 0-2.3 s, hover to 7.3 s, land (ground at about 10 s).
name: takeoff_land
description: Take off to 0.7 m, hover 5 s, land.
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 5}
  - land
expect:
  no_failsafe: true
  rmse_m: {x: 0.10, y: 0.10, z: 0.05}
