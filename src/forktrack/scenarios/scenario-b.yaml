# Scenario B of the paper (§6.2.1, Fig. 8b): a 20 m x 20 m hall with nothing inside the movement
# area of the forklift, so that every anchor link is LOS along the whole route.
# Reconstruction: the paper gives the floor size and the intent, not the anchor coordinates; the
# anchors stand on four pillars around the central work area, close enough that the whole route is
# within the channel model's 14 m range.
name: scenario-b
description: "Paper scenario B: 20 m x 20 m hall, empty movement area, four anchors, LOS everywhere"
building:
  walls:
    - {start: [0.0, 0.0], end: [20.0, 0.0], thickness_m: 0.3, height_m: 5.0}
    - {start: [20.0, 0.0], end: [20.0, 20.0], thickness_m: 0.3, height_m: 5.0}
    - {start: [20.0, 20.0], end: [0.0, 20.0], thickness_m: 0.3, height_m: 5.0}
    - {start: [0.0, 20.0], end: [0.0, 0.0], thickness_m: 0.3, height_m: 5.0}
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
