# Scenario A of the paper (§6.2.1, Fig. 8a): the 20 m x 20 m hall of scenario B (same anchors,
# same route) with interior walls and racks placed so that, along the route, some anchor links are
# NLOS-soft (a 0.1 m partition, the corner of a rack) and some NLOS-hard (a 0.3 m concrete wall
# and racks block the direct path; the signal arrives by one bounce on the hall's walls, several
# metres longer), and some are out of range.
# Reconstruction: the paper gives the floor size and the intent, not the coordinates. Only the
# geometry differs from scenario B; every model parameter is the same.
name: scenario-a
description: "Paper scenario A: scenario B's hall with interior walls and racks (NLOS-soft and NLOS-hard links)"
building:
  walls:
    - {start: [0.0, 0.0], end: [20.0, 0.0], thickness_m: 0.3, height_m: 5.0}
    - {start: [20.0, 0.0], end: [20.0, 20.0], thickness_m: 0.3, height_m: 5.0}
    - {start: [20.0, 20.0], end: [0.0, 20.0], thickness_m: 0.3, height_m: 5.0}
    - {start: [0.0, 20.0], end: [0.0, 0.0], thickness_m: 0.3, height_m: 5.0}
    # interior: a plasterboard partition (NLOS-soft) and a concrete wall stub (NLOS-hard)
    - {start: [5.5, 10.0], end: [5.5, 14.0], thickness_m: 0.1, height_m: 3.0}
    - {start: [15.0, 5.0], end: [15.0, 7.0], thickness_m: 0.3, height_m: 3.0}
    # a concrete dock wall south of anchor 2: the bounce surface of its NLOS-hard links
    - {start: [9.0, 2.0], end: [18.0, 2.0], thickness_m: 0.3, height_m: 3.0}
  obstacles:
    - {name: rack-sw, center: [4.9, 7.0], size: [1.8, 0.6], yaw_deg: 90.0, height_m: 2.5}
    - {name: rack-row-north, center: [10.5, 14.3], size: [4.0, 0.8], yaw_deg: 0.0, height_m: 3.0}
anchors:
  - {id: 1, x: 4.0, y: 4.0, z: 3.0}
  - {id: 2, x: 16.0, y: 4.0, z: 3.0}
  - {id: 3, x: 16.0, y: 16.0, z: 3.0}
  - {id: 4, x: 4.0, y: 16.0, z: 3.0}
vehicle:
  start: {x: 7.0, y: 7.0, yaw_deg: 0.0}
sensors:
  flow:
    # Floor quality for the PX4Flow camera (1 m left of the centre): the hall's painted concrete
    # (200) with a freshly sealed, glossy north-south strip (80: noisy, outlier-prone) that the
    # route crosses five times, and a dark, featureless loading-dock patch (35: the camera loses
    # track) under the camera while the forklift stops and turns north at the east side.
    floor_quality: 200
    zones:
      - {x_min: 8.6, y_min: 7.5, x_max: 9.4, y_max: 14.5, quality: 80}    # glossy strip
      - {x_min: 11.8, y_min: 9.0, x_max: 13.2, y_max: 12.0, quality: 35}  # dark dock area
route:
  commands:
    - stop 1
    - move 1.0 0.0 4.5          # straight run east
    - move 1.0 0.5 3.1          # left curve, radius 2 m
    - moveto 13.5 11.0 1.0      # north
    - move 1.0 0.5 3.1          # left curve, radius 2 m
    - moveto 8.0 13.0 1.0       # west along the north side
    - stop 1
    - spin 180                  # spin in place, now facing east
    - move -0.6 0.0 3.0         # reverse westwards
    - stop 1
    - moveto 7.5 9.5 1.0        # south
    - move 0.8 0.4 3.5          # left curve, radius 2 m
    - moveto 10.0 10.0 0.8
    - stop 1
    - spin 360                  # a full turn in place
    - moveto 12.0 8.0 1.0
    - move 0.8 0.6 5.0          # tight left curve, radius 1.33 m
    - stop 2
