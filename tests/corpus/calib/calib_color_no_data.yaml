%YAML:1.0
width: 1920
height: 1080
cameraMatrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
