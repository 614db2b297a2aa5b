# A ChArUco board of about the coded board's size (docs/targets.md): 57 x 35 squares of 20 mm
# (1140 x 700 mm, the coded default's 1140 x 740 mm less two rows: 57 x 37 squares would need
# 1054 markers, more than any OpenCV dictionary has) with 997 ArUco markers of 15 mm from
# DICT_5X5_1000 in the white squares; the same 20 mm square as boards/default.yaml, so the two
# give a view the same corners when both decode them. squares_y = 35 is odd, so the legacy
# (OpenCV < 4.6) and current layouts are the same. Partial views detect: every corner carries
# its id. Used by cells/sim-edv6007-charuco.yaml.
type: charuco
name: charuco-57x35-s20
squares_x: 57
squares_y: 35
square_mm: 20
marker_mm: 15
dictionary: DICT_5X5_1000
legacy_pattern: false
margin_mm: 25
px_per_mm: 4       # board.png resolution (4760 x 2900 px); print the PDF or SVG
