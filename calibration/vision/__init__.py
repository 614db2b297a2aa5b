"""Vision core: the coded board, the camera model, the renderer, the detector and PnP.

- :mod:`.mseq`: primitive polynomials over GF(2), m-sequences.
- :mod:`.board`: BoardSpec, BoardLayout, code generation and the uniqueness proof.
- :mod:`.board_files`: printable board content (PNG array, SVG text, PDF bytes).
- :mod:`.camera_model`: CameraModel (intrinsics, OpenCV distortion).
- :mod:`.render`: synthetic camera images of the board.

Arrays in, arrays out; files are read and written by ``armcal.tools`` and ``armcal.cell_config``.
"""
