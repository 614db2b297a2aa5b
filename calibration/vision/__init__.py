"""Vision core: the coded board, the camera model, the detector and PnP.

- :mod:`.mseq`: primitive polynomials over GF(2), m-sequences.
- :mod:`.board`: BoardSpec, BoardLayout, code generation and the uniqueness proof.
- :mod:`.board_files`: printable board content (PNG array, SVG text, PDF bytes).
- :mod:`.camera_model`: CameraModel (intrinsics, OpenCV distortion).
- :mod:`.detect`: corner detection and window decoding (Detection, detect_board).
- :mod:`.targets`: one interface over every target type (Target, TargetDetection,
  target_from_dict): the coded board, chessboard, ChArUco, circle grid.
- :mod:`.target_files`: printable content of the standard targets (PNG array, SVG, PDF).
- :mod:`.pose`: camera pose from one image by PnP (measure_pose, PoseMeasurement).
- :mod:`.intrinsics`: camera intrinsics from board views (calibrate_intrinsics).
- :mod:`.image`: image conversions (to_gray).

Arrays in, arrays out; files are read and written by ``armcal.tools`` and ``armcal.cell_config``.
No renderer: synthetic images are the simulated world's (:mod:`armcal.drivers.sim.render`).
"""
