# Three seams where each seam's best start alone (the advisor's pick) changes branch
# between seams twice; the program planner welds all three on one branch (test_program.py).
dt_s: 0.02
air_speed_share: 0.5
seams:
  - name: a
    start: {xyz_m: [0.85, -0.328, 1.569], aot_deg: [-17.7, 35.4, 41.6]}
    end: {xyz_m: [0.956, -0.257, 1.279], aot_deg: [-40.2, 25.7, 82.3]}
    duration_s: 2.0
  - name: b
    start: {xyz_m: [0.825, 0.119, 1.417], aot_deg: [34.0, 66.6, -55.0]}
    end: {xyz_m: [0.806, -0.194, 1.196], aot_deg: [27.1, 49.4, -32.7]}
    duration_s: 2.0
  - name: c
    start: {xyz_m: [0.596, -0.327, 1.451], aot_deg: [32.0, 59.2, 49.6]}
    end: {xyz_m: [0.345, -0.25, 1.538], aot_deg: [-17.3, 62.2, 18.0]}
    duration_s: 2.0
