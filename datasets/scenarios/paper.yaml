name: paper
summary: >-
  The paper's Section V flight: an F-16 trimmed straight and level at low altitude, an aggressive
  climb, a negative roll to inverted, inverted flight pulling positive pitch rate, a roll back to
  wings level with the nose high; 20 s through a city, nose camera 640x480, 60 deg, 30 fps.
aircraft: f16
initial: {altitude_m: 120.0, airspeed_m_s: 180.0, heading_deg: 0.0}
maneuver:
  - {until_s: 2.0, altitude_m: 120.0, phi_deg: 0.0}
  - {until_s: 4.0, q_deg_s: 18.0, phi_deg: 0.0}
  - {until_s: 6.0, theta_deg: 35.0, phi_deg: 0.0}
  - {until_s: 8.0, q_deg_s: 0.0, phi_deg: -180.0, p_max_deg_s: 120.0}
  - {until_s: 13.0, q_deg_s: 10.0, phi_deg: -180.0}
  - {until_s: 15.0, q_deg_s: 0.0, phi_deg: 0.0, p_max_deg_s: 120.0}
  - {until_s: 20.0, theta_deg: 15.0, phi_deg: 0.0}
camera:
  width_px: 640
  height_px: 480
  hfov_deg: 60.0
  fps: 30.0
  R_body_camera: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
  distortion: [0, 0, 0, 0, 0]
environment:
  seed: 0
