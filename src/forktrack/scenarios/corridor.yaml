# Replica of the measurement campaign of the paper's §3 ("Simulation Accuracy", Fig. 2): corridors
# of a university building, three anchors, a tag placed at known distances of 4-9 m in LOS,
# NLOS-soft and NLOS-hard positions.
# Reconstruction: the paper shows a photograph, not a plan. This replica is a 24 m x 10 m floor with
# a 2.4 m wide corridor along its south side, a concrete wall (0.3 m, with a 1.5 m doorway) and a
# plasterboard partition (0.1 m) between the corridor and two offices.
#   anchor 1 at the corridor's west end: LOS along the corridor;
#   anchor 2 in the east office behind the partition: NLOS-soft from the corridor;
#   anchor 3 in the west office behind the concrete wall: NLOS-hard from the corridor east of the
#   doorway (direct path through 0.3 m of concrete; the signal bounces on the corridor's south wall
#   and enters through the doorway, 1.0-1.2 m longer than the direct path).
# The survey lists the static tag positions of the campaign and the link class each must have.
name: corridor
description: "Replica of the paper's measurement corridors (§3): 3 anchors, LOS / NLOS-soft / NLOS-hard at 4-9 m"
building:
  walls:
    - {start: [0.0, 0.0], end: [24.0, 0.0], thickness_m: 0.3, height_m: 3.0}
    - {start: [24.0, 0.0], end: [24.0, 10.0], thickness_m: 0.3, height_m: 3.0}
    - {start: [24.0, 10.0], end: [0.0, 10.0], thickness_m: 0.3, height_m: 3.0}
    - {start: [0.0, 10.0], end: [0.0, 0.0], thickness_m: 0.3, height_m: 3.0}
    # corridor north side: concrete with a doorway at x 4.5-6.0, then a plasterboard partition
    - {start: [0.0, 2.4], end: [4.5, 2.4], thickness_m: 0.3, height_m: 3.0}
    - {start: [6.0, 2.4], end: [12.0, 2.4], thickness_m: 0.3, height_m: 3.0}
    - {start: [12.0, 2.4], end: [21.6, 2.4], thickness_m: 0.1, height_m: 3.0}
    # office walls
    - {start: [12.0, 2.4], end: [12.0, 10.0], thickness_m: 0.3, height_m: 3.0}
    - {start: [21.6, 2.4], end: [21.6, 10.0], thickness_m: 0.3, height_m: 3.0}
anchors:
  - {id: 1, x: 0.8, y: 1.2, z: 1.5}
  - {id: 2, x: 20.0, y: 4.5, z: 1.5}
  - {id: 3, x: 3.0, y: 4.0, z: 1.5}
vehicle:
  start: {x: 1.8, y: 1.2, yaw_deg: 0.0}
  footprint_radius_m: 0.4
route:
  commands:
    - stop 1
    - moveto 12.0 1.2 0.8       # along the corridor, past the doorway
    - stop 2
    - moveto 22.0 1.2 0.8       # along the partition to the east end
    - stop 1
    - spin 180                  # turn in place at the end of the corridor
    - move 0.6 0.12 4.0         # gentle left curve back west
    - moveto 16.0 1.2 0.8
    - stop 1
    - move -0.5 0.0 6.0         # reverse east
    - stop 1
    - moveto 3.0 1.2 0.8        # back to the west end
    - stop 2
survey:
  # LOS to anchor 1 at 4-9 m
  - {x: 4.8, y: 1.2, expected: {1: los}}
  - {x: 5.8, y: 1.2, expected: {1: los}}
  - {x: 6.8, y: 1.2, expected: {1: los}}
  - {x: 7.8, y: 1.2, expected: {1: los}}
  - {x: 8.8, y: 1.2, expected: {1: los, 3: nlos_hard}}
  - {x: 9.8, y: 1.2, expected: {1: los, 3: nlos_hard}}
  # NLOS-soft to anchor 2 (through the partition) at 4-8 m
  - {x: 17.6, y: 1.2, expected: {2: nlos_soft}}
  - {x: 16.5, y: 1.2, expected: {2: nlos_soft}}
  - {x: 15.4, y: 1.2, expected: {2: nlos_soft}}
  - {x: 14.3, y: 1.2, expected: {2: nlos_soft}}
  - {x: 13.2, y: 1.2, expected: {2: nlos_soft}}
  - {x: 12.5, y: 1.2, expected: {2: nlos_soft}}
  # NLOS-hard to anchor 3 (behind the concrete wall) at 6-9 m
  - {x: 8.5, y: 1.2, expected: {3: nlos_hard}}
  - {x: 9.5, y: 1.2, expected: {3: nlos_hard}}
  - {x: 10.5, y: 1.2, expected: {3: nlos_hard}}
  - {x: 11.0, y: 1.2, expected: {3: nlos_hard}}
  # out of range / no path
  - {x: 20.0, y: 1.2, expected: {1: out, 3: out}}
