# The chessboard of cells/sim-edv6007-chessboard.yaml (docs/targets.md, "A chessboard"): 14 x 9
# INNER corners, so 15 x 10 squares of 20 mm (300 x 200 mm); with 15 mm margins the page is
# 330 x 230 mm, an A3 sheet. The largest 20 mm chessboard that stays wholly in view in every
# pose of the routine the 9 x 6 one does (benchmarks/chessboard_fit.py): 126 corners a view
# against 54. 14 + 9 is odd, so the colours of the corner squares tell the board from its
# 180-degree turn (armcal run needs that: its views roll). The whole board must be in view.
type: chessboard
name: chessboard-14x9-s20
cols: 14           # inner corners per row (along target x)
rows: 9            # inner corners per column (along target y)
square_mm: 20
margin_mm: 15      # holds the two 100 mm rulers and the title line
px_per_mm: 10      # board.png resolution (3300 x 2300 px); print the PDF or SVG
