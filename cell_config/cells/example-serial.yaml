# EXAMPLE of a real cell whose robot controller speaks a line protocol over a serial port
# (RS-232 / USB adapter): armcal's default protocol is controllers/default-serial.yaml
# (documented in docs/drivers-controller.md); describe your controller's own commands in a copy
# of that file and point `protocol` at it. Format: docs/cell-format.md.
#
# To try it against the simulator: `armcal sim-controller --cell cell_config/cells/sim-edv6007.yaml
# --serial-link /tmp/armcal-tty` and set device: /tmp/armcal-tty.
name: example-serial
robot: robots/edv6007.yaml

camera:
  backend: v4l2
  device: /dev/v4l/by-id/usb-046d_HD_Pro_Webcam_C920_ABCD1234-video-index0
  settings: {width: 1920, height: 1080, pixel_format: MJPG, fps: 30, exposure: 156, focus: 0, gain: null}
  capture_timeout_s: 2.0
  stale_frames: 2

board: boards/default.yaml

controller:
  backend: serial
  device: /dev/serial/by-id/usb-FTDI_FT232R_USB_UART_A1B2C3D4-if00-port0   # ls /dev/serial/by-id/
  protocol: controllers/default-serial.yaml
  baudrate: 115200                    # default: the protocol file's
  timeout_s: 0.5                      # deadline for one reply line
  retries: 2                          # GETJ, STAT, LAST only; MOVJ/STOP are never re-sent
  reconnect_attempts: 3
  poll_period_s: 0.05

safety:
  max_joint_speed_deg_s: 15
  max_step_deg: 30
  joint_limits_deg: null              # the robot file's limits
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

