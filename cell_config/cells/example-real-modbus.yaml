# EXAMPLE of a real cell: a USB camera on the flange (V4L2) and a robot controller that runs a
# small program implementing armcal's Modbus/TCP register map (controllers/default-modbus.yaml,
# table in docs/drivers-controller.md). Copy it, then change the device path, the controller
# address and the safety limits to your cell. Format: docs/cell-format.md.
#
# Before the first motion `armcal run` asks for confirmation (unless --yes). Try it dry first:
#   armcal run --cell my-cell.yaml --dry-run
name: example-real-modbus
robot: robots/edv6007.yaml

camera:
  backend: v4l2
  device: /dev/v4l/by-id/usb-046d_HD_Pro_Webcam_C920_ABCD1234-video-index0   # ls /dev/v4l/by-id/
  # model: cameras/my-camera.yaml     # intrinsics; without it the routine calibrates them first
  settings: {width: 1920, height: 1080, pixel_format: MJPG, fps: 30, exposure: 156, focus: 0, gain: null}
  capture_timeout_s: 2.0
  stale_frames: 2

board: boards/default.yaml

controller:
  backend: modbus_tcp
  host: 192.168.0.10                  # the robot controller's Modbus/TCP server
  port: 502
  device_id: 1                        # Modbus unit id
  map: controllers/default-modbus.yaml   # or your own map with the same fields
  timeout_s: 0.5                      # per request
  retries: 2                          # reads only; a motion write is never retried blindly
  reconnect_attempts: 3
  ack_timeout_s: 1.0                  # the robot program must echo command_seq within this
  poll_period_s: 0.05                 # status polls while waiting in position

safety:
  max_joint_speed_deg_s: 15           # start slow; every move is capped at this
  max_step_deg: 30                    # refuse any single move larger than this on any joint
  joint_limits_deg:                   # tighter than the robot's limits: keep clear of fixtures
    - [-120, 120]
    - [-80, 130]
    - [-140, 120]
    - [-170, 170]
    - [-115, 115]
    - [-350, 350]
  move_timeout_s: 60

routine:
  settle_s: 0.3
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
  measurement: all                    # all decoded corners, or window (the paper's centre window)
  # Where the camera is bolted on the flange, roughly (a few mm and degrees are fine), in the
  # flange frame: only used to plan the first moves; the hand-eye step measures the real mount.
  mount_guess:
    translation_mm: [40.0, 0.0, -50.0]
    rotation_deg: [180.0, 0.0, 0.0]   # rotation vector: the camera looks along -z of the flange

