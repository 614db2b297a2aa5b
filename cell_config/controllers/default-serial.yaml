# armcal's default serial line protocol: what a robot-side program implements so that armcal
# can drive the arm over RS-232/USB serial. Format and handshake: docs/drivers-controller.md.
#
# One request line, one reply line. Each line is: body, then (checksum: xor) "*" and two
# upper-case hex digits of the XOR of every body byte (BCC), then the terminator CR LF.
# Example:  "GETJ*1C\r\n"  ->  "J 10.000 -5.000 0.000 0.000 12.500 -20.000*7A\r\n"
#
# Motion commands carry a sequence number (1..65535) chosen by armcal. The controller acts on
# a seq only once (a repeated seq gets the same ACK again without moving) and remembers the
# last one it handled, which LAST reports; armcal never re-sends a motion command after a lost
# reply, it asks LAST instead. ACK result codes: 0 accepted, 1 unknown command, 2 out of
# range, 3 fault active, 4 e-stop, 5 not in remote mode, 6 bad value.
#
# Joint angles in degrees with 3 decimals, speed in deg/s (the fastest joint of a synchronous
# point-to-point move). Status flags are 0/1.
name: armcal-default-line
encoding: ascii
terminator: "\r\n"
checksum: xor
checksum_separator: "*"
baudrate: 115200
max_line_bytes: 256
commands:
  read_joints:
    doc: actual joint positions q1..q6, deg
    request: "GETJ"
    request_pattern: 'GETJ'
    reply: "J {j1:.3f} {j2:.3f} {j3:.3f} {j4:.3f} {j5:.3f} {j6:.3f}"
    reply_pattern: 'J (?P<j1>-?\d+(?:\.\d+)?) (?P<j2>-?\d+(?:\.\d+)?) (?P<j3>-?\d+(?:\.\d+)?) (?P<j4>-?\d+(?:\.\d+)?) (?P<j5>-?\d+(?:\.\d+)?) (?P<j6>-?\d+(?:\.\d+)?)'
  status:
    doc: ready moving in_position fault fault_code estop remote_mode
    request: "STAT"
    request_pattern: 'STAT'
    reply: "S {ready:d} {moving:d} {in_position:d} {fault:d} {fault_code:d} {estop:d} {remote_mode:d}"
    reply_pattern: 'S (?P<ready>[01]) (?P<moving>[01]) (?P<in_position>[01]) (?P<fault>[01]) (?P<fault_code>\d+) (?P<estop>[01]) (?P<remote_mode>[01])'
  move:
    doc: synchronous joint move to q1..q6 (deg) at speed (deg/s)
    request: "MOVJ {seq:d} {j1:.3f} {j2:.3f} {j3:.3f} {j4:.3f} {j5:.3f} {j6:.3f} {speed:.3f}"
    request_pattern: 'MOVJ (?P<seq>\d+) (?P<j1>-?\d+(?:\.\d+)?) (?P<j2>-?\d+(?:\.\d+)?) (?P<j3>-?\d+(?:\.\d+)?) (?P<j4>-?\d+(?:\.\d+)?) (?P<j5>-?\d+(?:\.\d+)?) (?P<j6>-?\d+(?:\.\d+)?) (?P<speed>\d+(?:\.\d+)?)'
    reply: "ACK {seq:d} {result:d}"
    reply_pattern: 'ACK (?P<seq>\d+) (?P<result>\d+)'
  stop:
    doc: decelerate and hold where the arm is
    request: "STOP {seq:d}"
    request_pattern: 'STOP (?P<seq>\d+)'
    reply: "ACK {seq:d} {result:d}"
    reply_pattern: 'ACK (?P<seq>\d+) (?P<result>\d+)'
  last:
    doc: the last motion command seq handled and its result (0 0 after power-up)
    request: "LAST"
    request_pattern: 'LAST'
    reply: "ACK {seq:d} {result:d}"
    reply_pattern: 'ACK (?P<seq>\d+) (?P<result>\d+)'
# Any request may get this instead (bad checksum 90, unknown command 91, malformed 92):
error: "ERR {code:d} {message}"
error_pattern: 'ERR (?P<code>\d+)(?: (?P<message>.*))?'
