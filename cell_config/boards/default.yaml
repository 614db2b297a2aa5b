# The default coded checkerboard (docs/board.md): a 1190 x 790 mm print (board 1140 x 740 mm
# plus 25 mm margins holding the two 100 mm rulers) for a 1920x1080, 120 deg camera at
# 200-400 mm. A 20 mm square is 28 px at 400 mm and 55 px at 200 mm; the 4 x 9 window
# (80 x 180 mm) stays in the central third of the image at every working distance.
# 37 rows need 10 slices of the degree-9 m-sequence, each giving 57 - 9 + 1 = 49 window
# positions: 490 distinct 9-bit words of the 511 in one period, so every window is unique.
name: default-57x37-s20
square_mm: 20
rows: 37
cols: 57
window: [4, 9]          # m x n squares; n is the polynomial degree
polynomial: [9, 4, 0]   # x^9 + x^4 + 1, verified primitive when loaded ("auto" to pick one)
mark_radius: 0.3        # half-disc radius / square; 0.41 s clear of every corner
margin_mm: 25
px_per_mm: 4            # board.png resolution (4760 x 3160 px); print the PDF or SVG
