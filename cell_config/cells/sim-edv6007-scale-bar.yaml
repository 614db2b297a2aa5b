# The realistic simulated cell (sim-edv6007.yaml: every error source of a real cell at mid
# values) with a loose scale bar lying on the board: a 590 x 30 x 12 mm bar whose two coded
# marks (a cross with an ArUco marker of DICT_4X4_50 beside it, docs/board.md "A loose scale
# bar") are 480.000 mm apart, certified as 479.999 mm with a sigma of 0.005 mm (the TRUE
# distance plus N(0, 0.005 mm) drawn from the seed, index 0, as drivers/sim/scale_readings.py
# draws). The camera sees the bar in most views; the joint estimate triangulates its marks
# from the fitted views and takes the certified length as one more scale reference. The steel
# rule is read as on the other cells; no calipers. Format: docs/cell-format.md.
name: sim-edv6007-scale-bar
robot: robots/edv6007.yaml            # the nominal model the solver starts from

camera:
  backend: simulated
  # No camera.model: the routine calibrates the intrinsics itself first (step 0), on this
  # cell's bent, scaled print through MJPG, as a user does when the pre-flight says a model does
  # not fit (docs/camera-check.md). Given `model: cameras/sim-1080p-120.yaml`, the routine would
  # get that file while the images obey it off by simulation.camera_error, as after a casual
  # earlier calibration: the pre-flight says it does not fit (2 px RMS) and the joint estimate
  # refines it; a model more than 5 px off is refused (docs/simulation.md).
  simulated_model: cameras/sim-1080p-120.yaml   # the nominal intrinsics; the truth is this off by simulation.camera_error
  # A simulated camera accepts any format and rate; exposure/focus/gain have no effect
  # (simulation.image sets blur, noise, vignetting and exposure). docs/drivers-camera.md
  settings: {width: 1920, height: 1080, pixel_format: MJPG, fps: 30, exposure: auto, focus: null, gain: null}
  capture_timeout_s: 2.0
  stale_frames: 2

board: boards/default.yaml

controller:                           # keys: docs/drivers-controller.md
  backend: modbus_tcp
  host: 127.0.0.1                     # the in-process simulator listens here (loopback only)
  port: 0                             # 0: any free port (the routine then uses the actual one)
  device_id: 1
  map: controllers/default-modbus.yaml
  timeout_s: 1.0                      # per request
  retries: 2                          # for reads only; a motion write is never retried blindly
  reconnect_attempts: 3               # bounded reconnection after a dropped link
  ack_timeout_s: 2.0                  # the controller must echo command_seq within this
  poll_period_s: 0.002                # status polls while waiting in position (wall s: 0.05 s of the 25x simulated arm)

safety:                               # checked before anything is sent (docs/cell-format.md)
  max_joint_speed_deg_s: 30           # every move is capped at this, whatever is asked
  max_step_deg: 45                    # refuse a single move larger than this on any joint
  joint_limits_deg: null              # null: the robot file's limits; or 6 [min, max] pairs, deg
  move_timeout_s: 30                  # wait_in_position gives up (and stops the arm) after this

routine:
  settle_s: 0.002                     # after in-position, before the frame (wall s: 0.05 s of the
                                      # simulated arm, which runs time_scale = 25 times faster)
  hand_eye:
    joint6_deg: [-60, -40, -20, 0, 20, 40, 60]
    joint5_deg: [-45, -30, -15, 0, 15, 30, 45]
  board_frame:
    travel_mm: 120
    steps: 7
  sphere:
    distance_mm: 300
    radius_mm: 75
    points: 94
    orientation: varied               # varied (default: tilted and rolled views) or fixed (the paper)
  holdout_fraction: 0.2
  verification_points: 20
  measurement: all                    # all decoded corners (default), or window (the paper's centre window)
  frame_rotation: full                # estimate the measurement axes' small tilt too (the board is never exactly level)
  approach_deg: 0.5                   # every pose approached from below in every joint: the gear play is taken up the same way
  joint:
    # The squares area as a steel rule reads it on the mounted print (docs/board.md, "What to
    # measure"): the true print is 1142.85 x 738.89 mm (simulation.print below); the reading,
    # N(0, 0.3 mm) drawn with the seed and read to the rule's 0.5 mm, is off by +0.15 / +0.11 mm.
    board_measured_mm: [1143.0, 739.0]
    board_measured_sigma_mm: 0.3
    # The scale bar: its two marks' ArUco ids, the certified distance between them and its sigma.
    scale_references:
      - {kind: scale_bar, marks: [3, 7], distance_mm: 479.999, sigma_mm: 0.005}
    # With the scale measured this finely the shoulder's gravity sag shows: its term is
    # determined by the views, the elbow's is not (docs/solve.md, "Compliance").
    compliance: [2]
  # Where the camera is bolted on the flange, roughly (a few mm and degrees are fine): only
  # used to plan the first moves; the hand-eye step measures the real mount.
  mount_guess:
    translation_mm: [35.0, 5.0, -45.0]
    rotation_deg: [180.0, 0.0, 0.0]

simulation:
  seed: 20260101
  serve: modbus                       # modbus, serial or both: what the simulated controller serves
  time_scale: 25                      # simulated seconds per wall second (moves, settling)
  max_speed_deg_s: 250                # the simulated controller's own speed cap
  watchdog_s: 0                       # >0: stop the arm when the heartbeat stalls this long
  start_joints_deg: [0, 0, 0, 0, 0, 0]
  # True geometry = nominal + this error set, unknown to the solver.
  error_set:
    length_sigma_mm: 0.8
    angle_sigma_deg: 0.1
  # Where the board lies (nearly level, 1.5 deg about Z, 0.02 deg tilt) and the camera mount.
  board_centre_base_mm: [500.0, 0.0, 496.0]
  board_yaw_deg: 1.5
  board_tilt_deg: 0.02
  flange_cam:
    translation_mm: [40.0, 0.0, -50.0]
    rotation_deg: [180.0, 0.0, 0.0]   # rotation vector: camera looks along -z of the flange
  joint_noise_deg: 0.0                # Gaussian noise on joint readings (before 0.001 deg quantisation)
  settle_time_s: 0.05                 # simulated seconds from arrival to in-position
  # MJPG at quality 90; auto exposure: the gain differs by ~5 % between frames
  image: {blur_px: 0.6, noise_sigma: 2.0, vignetting: 0.15, exposure_jitter: 0.05, jpeg_quality: 90}
  # The error sources of a real cell (docs/cell-format.md, "simulation"); a value may also be
  # a range [lo, hi], drawn with the seed.
  print:                              # an office laser print on foam board
    scale_x_pct: 0.25                 # the print is 0.25 % larger than the layout along x
    scale_y_pct: -0.15                # and 0.15 % smaller along y (paper feed vs scan)
    bow_x_mm: 0.3                     # the middle stands 0.3 mm off the line of the x edges
    bow_y_mm: -0.2
    twist_mm: 0.25                    # corners +-0.25 mm off the plane of the edge middles
    waviness: {amplitude_mm: 0.03, wavelength_mm: 250}
  camera_error:                       # the images' true intrinsics = camera.simulated_model off by this
    fx_pct: 0.3
    fy_pct: 0.25
    cx_px: 2.0
    cy_px: -1.5
    k1_pct: -5.0                      # k1 -0.035 -> -0.03325
  # The bar as it really lies: 70 mm below the board's centre (+y), 2 deg off the x axis,
  # resting on the print's highest point under it; its marks 480.000 mm apart (the TRUE value).
  scale_bar: {centre_mm: [570.0, 440.0], yaw_deg: 2.0, length_mm: 590, width_mm: 30, height_mm: 12,
              distance_mm: 480.0, marker_mm: 20, cross_mm: 8, offset_mm: 20, ids: [3, 7]}
  arm:
    repeatability_deg: 0.00125        # link scatter per move (ISO 9283 +-0.03 mm), encoder-blind
    backlash_deg: 0.006               # play per joint; the link lags half of it
    gravity_compliance_deg: {joint2: 0.0175, joint3: 0.0175}   # at the largest gravity torque
    encoder_resolution_deg: 0.0001
    thermal: {growth_ppm: 30, time_constant_moves: 150}       # ~0.03 mm over the reach when warm
