# armcal's default Modbus/TCP register map: what a robot-side program implements so that
# armcal can drive the arm. Table and handshake: docs/drivers-controller.md.
#
# Addresses are 0-based protocol addresses (on the wire; `mbpoll -0`). 32-bit values take
# two registers, high word first (word_order: big; `mbpoll -B`). Engineering value =
# raw * scale. Joint angles are int32 millidegrees.
#
# Handshake (no timed pulses): the client writes joint_target, speed, command and
# command_seq in ONE write (FC16, registers 100..114). The controller acts when command_seq
# differs from the last one it handled, then echoes it in ack_seq with ack_result
# (0 accepted; 1 unknown command, 2 out of range, 3 fault active, 4 e-stop, 5 not remote,
# 6 bad value). A rewrite of the same command_seq is never acted on twice.
# Heartbeat: the client writes `heartbeat` (any value, usually a counter); the controller
# copies it to heartbeat_echo every cycle. A controller may stop the arm when the heartbeat
# stops changing during a move (watchdog); the simulator can (simulation.watchdog_s).
name: armcal-default
version: 1
device_id: 1
word_order: big
fields:
  # --- controller -> client (input registers, FC4) ----------------------------------
  joint_actual:   {type: input, address: 0,  dtype: int32, count: 6, scale: 0.001, unit: deg,
                   doc: "actual joint positions q1..q6 (encoder readings)"}
  status_bits:    {type: input, address: 12, dtype: uint16,
                   bits: {ready: 0, moving: 1, in_position: 2, fault: 3, estop: 4, remote_mode: 5},
                   doc: "state flags; in_position refers to the last accepted command, after settling"}
  fault_code:     {type: input, address: 13, dtype: uint16, doc: "0 = no fault"}
  ack_seq:        {type: input, address: 14, dtype: uint16, doc: "echo of the last command_seq handled"}
  ack_result:     {type: input, address: 15, dtype: uint16, doc: "result of that command, 0 = accepted"}
  heartbeat_echo: {type: input, address: 16, dtype: uint16, doc: "copy of the heartbeat register"}
  # --- client -> controller (holding registers, FC3 read / FC16 write) ----------------
  joint_target:   {type: holding, address: 100, dtype: int32, count: 6, scale: 0.001, unit: deg,
                   doc: "target joint positions q1..q6 for move_joints"}
  speed:          {type: holding, address: 112, dtype: uint16, scale: 0.01, unit: deg/s,
                   doc: "speed of the fastest joint (synchronous point-to-point move)"}
  command:        {type: holding, address: 113, dtype: uint16, doc: "command code (commands below)"}
  command_seq:    {type: holding, address: 114, dtype: uint16, doc: "new value = new command; last of the block"}
  heartbeat:      {type: holding, address: 115, dtype: uint16, doc: "written by the client; echoed"}
commands:
  move_joints: 1
  stop: 2
  reset_fault: 3
