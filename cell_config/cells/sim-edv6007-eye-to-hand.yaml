# Eye-to-hand: the realistic simulated cell (sim-edv6007.yaml: every error source of a real
# cell at mid values) with the camera FIXED in the base frame, looking up, and the board ON THE
# FLANGE: boards/chessboard-14x9-s20.yaml (14 x 9 inner corners, squares of 20 mm, 300 x 200 mm)
# on a plate 20 mm under the flange, its axes along the flange's, 350 mm above the camera at
# the start pose. The routine (docs/routine.md, "A fixed camera") plans views that keep the
# whole board in the fixed camera's image at diverse joint configurations and tilts, and the
# joint estimate (setup eye-to-hand, docs/solve.md) identifies the arm, T_base_cam and
# T_flange_board. The staged hand-eye and board-frame steps are defined for a camera on the
# flange and are skipped. Everything else is sim-edv6007-chessboard.yaml's. Format:
# docs/cell-format.md ("camera.mount").
name: sim-edv6007-eye-to-hand
robot: robots/edv6007.yaml            # the nominal model the solver starts from

camera:
  backend: simulated
  mount: fixed                        # fixed in the base frame (eye-to-hand); flange (the default): on the arm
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

board: boards/chessboard-14x9-s20.yaml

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
  sphere:
    distance_mm: 350                 # with a fixed camera: the board's distance from it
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
    # measure"): the true print is 300.75 x 199.70 mm (simulation.print below); read to the
    # rule's 0.5 mm, off by +0.25 / -0.20 mm.
    board_measured_mm: [301.0, 199.5]
    board_measured_sigma_mm: 0.3
  # Where the fixed camera stands and where the board is bolted on the flange, roughly (a few
  # mm and degrees are fine): only used to plan the first views; the joint estimate measures
  # both (simulation.base_cam and simulation.flange_board below are the truth).
  camera_guess:                       # T_base_cam: 350 mm under the board, looking up (+z of the base)
    translation_mm: [500.0, 0.0, 476.0]
    rotation_deg: [0.0, 0.0, 0.0]
  board_mount_guess:                  # T_flange_board: the squares' centre on the flange axis, 20 mm under it
    translation_mm: [-150.0, -100.0, -20.0]
    rotation_deg: [0.0, 0.0, 0.0]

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
  # The fixed camera and the board on the flange as they really are (the routine's guesses
  # above are 3-5 mm and 1.4-1.8 deg off, as a mount measured with a ruler).
  base_cam:
    translation_mm: [504.0, -3.0, 472.0]
    rotation_deg: [0.8, -0.6, 1.5]
  flange_board:
    translation_mm: [-146.0, -104.0, -23.0]
    rotation_deg: [0.5, -0.4, 1.2]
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
  arm:
    repeatability_deg: 0.00125        # link scatter per move (ISO 9283 +-0.03 mm), encoder-blind
    backlash_deg: 0.006               # play per joint; the link lags half of it
    gravity_compliance_deg: {joint2: 0.0175, joint3: 0.0175}   # at the largest gravity torque
    encoder_resolution_deg: 0.0001
    thermal: {growth_ppm: 30, time_constant_moves: 150}       # ~0.03 mm over the reach when warm
