name: low-slow
summary: >-
  Low and slow among buildings: a Cessna 172 at 50 m and 45 m/s down a street of tall buildings,
  gentle weaving turns and a shallow climb; 20 s, nose camera 640x480, 60 deg, 30 fps.
aircraft: c172p
initial: {altitude_m: 50.0, airspeed_m_s: 45.0, heading_deg: 90.0}
maneuver:
  - {until_s: 3.0, altitude_m: 50.0, phi_deg: 0.0}
  - {until_s: 8.0, altitude_m: 50.0, heading_deg: 110.0, bank_max_deg: 20.0, p_max_deg_s: 15.0}
  - {until_s: 13.0, altitude_m: 50.0, heading_deg: 80.0, bank_max_deg: 20.0, p_max_deg_s: 15.0}
  - {until_s: 20.0, gamma_deg: 4.0, heading_deg: 90.0, bank_max_deg: 20.0, p_max_deg_s: 15.0,
     throttle: 1.0}
camera:
  width_px: 640
  height_px: 480
  hfov_deg: 60.0
  fps: 30.0
  R_body_camera: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
environment:
  seed: 2
  city:
    corridor_half_width_m: 200.0
    ahead_m: 600.0
    lot_m: 50.0
    footprint_m: [15.0, 40.0]
    height_m: [10.0, 90.0]
    fill: 0.5
    clearance_m: 20.0
  ground: {density_per_km2: 400.0, margin_m: 1000.0}
  clutter: {count: 300, distance_m: [3000.0, 8000.0], elevation_deg: [0.0, 60.0]}
