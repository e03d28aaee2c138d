%YAML:1.0
width: 1920
height: 1080
cameraMatrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0., 0., 959.26, 0., 1051.17, 529.11, 0., 0., 1. ]
