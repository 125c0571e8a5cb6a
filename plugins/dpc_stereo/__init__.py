"""dpc_stereo: an OpenCV stereo tracker for dpc (thesis §3.1).

Calibration of a camera pair from ChArUco or chessboard images, sub-pixel
detection of circular retro-reflective targets, epipolar matching and
triangulation for any calibrated geometry, target models located by
rigid-distance consistency and refined on the reprojection error, the ``stereo``
tracker plugin, the ``dpc stereo`` commands and a deterministic renderer of test
images. Modules (OpenCV is imported inside the functions that need it):

``geometry``   cameras, distortion, epipolar distance, triangulation
``calibfile``  the FileStorage calibration file (M1 D1 M2 D2 R T image_size, mm)
``calibrate``  stereo calibration from board images
``targets``    blob detection with sub-pixel centres
``matching``   epipolar matching and triangulation of the centres
``model``      model files, correspondence, pose, refinement, covariance
``pipeline``   image pair → poses; image loading and checks
``tracker``    the ``stereo`` tracker (image sequence or two cv2.VideoCapture)
``render``     the renderer; ``scenes`` standard models and scenes; ``dataset`` writers
``cli``        ``dpc stereo calibrate|locate|triangulate|detect|info|render``
"""
