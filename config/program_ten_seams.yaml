# A welding program of ten seams and their air moves, for `rv12l program` (README: timing).
# Poses: X Y Z in m, the paper's A O T in deg; speed_m_s: the peak welding speed along each seam.
dt_s: 0.01
air_speed_share: 0.5
home_deg: [0, 45, 90, 0, 45, 0]
seams:
- name: seam_01
  start:
    xyz_m: [0.658, 0.721, 0.944]
    aot_deg: [59.0, 49.1, 6.0]
  end:
    xyz_m: [0.332, 0.947, 1.056]
    aot_deg: [66.3, 49.8, 19.6]
  speed_m_s: 0.2
- name: seam_02
  start:
    xyz_m: [0.842, 0.466, 1.559]
    aot_deg: [0.1, 9.3, -1.4]
  end:
    xyz_m: [0.631, 0.386, 1.322]
    aot_deg: [36.5, 7.9, -2.7]
  speed_m_s: 0.2
- name: seam_03
  start:
    xyz_m: [0.85, -0.328, 1.569]
    aot_deg: [-17.7, 35.4, 41.6]
  end:
    xyz_m: [0.956, -0.257, 1.279]
    aot_deg: [-40.2, 25.7, 82.3]
  speed_m_s: 0.2
- name: seam_04
  start:
    xyz_m: [0.889, -0.176, 1.775]
    aot_deg: [-34.4, 47.5, 52.9]
  end:
    xyz_m: [0.888, 0.049, 1.716]
    aot_deg: [-17.8, 96.8, 58.1]
  speed_m_s: 0.2
- name: seam_05
  start:
    xyz_m: [0.411, 0.723, 0.954]
    aot_deg: [-40.3, 16.1, -54.5]
  end:
    xyz_m: [0.425, 0.65, 1.143]
    aot_deg: [-53.4, -15.5, -41.5]
  speed_m_s: 0.2
- name: seam_06
  start:
    xyz_m: [0.827, -0.259, 0.932]
    aot_deg: [-75.2, 111.2, 14.7]
  end:
    xyz_m: [0.814, -0.035, 0.703]
    aot_deg: [2.3, 93.8, -3.6]
  speed_m_s: 0.2
- name: seam_07
  start:
    xyz_m: [0.364, 0.211, 1.416]
    aot_deg: [74.8, 80.4, 23.1]
  end:
    xyz_m: [0.521, 0.425, 1.304]
    aot_deg: [85.7, 85.4, 6.3]
  speed_m_s: 0.2
- name: seam_08
  start:
    xyz_m: [0.703, 0.747, 1.258]
    aot_deg: [10.9, 74.4, -30.0]
  end:
    xyz_m: [0.583, 0.571, 1.293]
    aot_deg: [19.0, 98.2, -37.5]
  speed_m_s: 0.2
- name: seam_09
  start:
    xyz_m: [0.709, -0.696, 0.852]
    aot_deg: [-89.5, 43.9, -53.0]
  end:
    xyz_m: [0.618, -0.724, 0.502]
    aot_deg: [-91.5, 27.9, -75.7]
  speed_m_s: 0.2
- name: seam_10
  start:
    xyz_m: [0.513, -0.521, 1.285]
    aot_deg: [-83.3, 100.0, -53.8]
  end:
    xyz_m: [0.511, -0.942, 1.496]
    aot_deg: [-62.6, 73.4, -39.5]
  speed_m_s: 0.2
