name: cruise
summary: >-
  A gentle cruise: an F-16 at 300 m and 150 m/s, two 30 deg-bank turns (left to heading -40 deg,
  then right back to north) with altitude held; 40 s over the city, nose camera 640x480, 60 deg, 30 fps.
aircraft: f16
initial: {altitude_m: 300.0, airspeed_m_s: 150.0, heading_deg: 0.0}
maneuver:
  - {until_s: 4.0, altitude_m: 300.0, phi_deg: 0.0}
  - {until_s: 20.0, altitude_m: 300.0, heading_deg: -40.0, bank_max_deg: 30.0, p_max_deg_s: 15.0}
  - {until_s: 36.0, altitude_m: 300.0, heading_deg: 0.0, bank_max_deg: 30.0, p_max_deg_s: 15.0}
  - {until_s: 40.0, altitude_m: 300.0, phi_deg: 0.0, p_max_deg_s: 15.0}
camera:
  width_px: 640
  height_px: 480
  hfov_deg: 60.0
  fps: 30.0
  R_body_camera: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
environment:
  seed: 1
  city: {corridor_half_width_m: 300.0, fill: 0.2, face_grid_m: 30.0}
  ground: {density_per_km2: 20.0}
