# The embedded demo show: 100 drones (any N from 10 to 1,000 with --drones N), 54 s from takeoff to landed.
# Keys are validated by planner/show.py; errors name the key. Positions are metres in the show frame.
name: demo
drones: 100

origin:                      # show origin (WGS84) and the compass heading of the show frame's +y axis
  lat: 47.397742
  lon: 8.545594
  alt: 488.0
  heading_deg: 0.0

takeoff:
  spacing_m: 3.0             # ground grid pitch; each drone lands on its own spot
  altitude_m: 5.0            # vertical climb before the first transition
  row_interval_s: 0.5        # rows (along +x) take off one after another
  color: [32, 32, 32]

formations:                  # each: a generator (sphere, ring, helix, cube_lattice, takeoff_grid) or a CSV file
  - name: sphere
    generator: sphere
    params: {spacing_m: 3.0, center: [0, 0, 25]}
    hold_s: 3
    color: [255, 40, 40]
  - name: helix
    generator: helix
    params: {spacing_m: 3.0, center: [0, 0, 25]}
    hold_s: 3
    color: [40, 120, 255]
  - name: cube
    generator: cube_lattice
    params: {spacing_m: 3.0, center: [0, 0, 22]}
    hold_s: 3
    color: [40, 255, 120]

policy:
  abort: land                # land | hold
  allow_exclude: true        # a drone that fails preflight may be left out
  rtk_required: false        # the simulated fleet has no RTK base by default
  countdown_s: 10
  rtk_loss: hold             # continue | hold
