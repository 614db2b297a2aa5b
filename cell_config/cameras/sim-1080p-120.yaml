# The simulated flange camera: 1920x1080, fx = fy = 960 / tan(60 deg) = 554.26 px (120 deg
# horizontal field of view as a pinhole; 123 deg with the distortion below), principal point
# at the image centre in OpenCV's convention (pixel centres at integers), mild barrel
# distortion (image corner pulled in by about 6 %) and a trace of decentring.
name: sim-1080p-120
image_size: [1920, 1080]
camera_matrix:
  - [554.26, 0.0, 959.5]
  - [0.0, 554.26, 539.5]
  - [0.0, 0.0, 1.0]
dist_coeffs: [-0.035, 0.0045, 0.0002, -0.0001, 0.0]   # k1, k2, p1, p2, k3
