%YAML:1.0
---
K1: !!opencv-matrzx
   rows: 3
   cols: 3
   dt: d
   data: [ 9.0, 0., 48., 0., 90., 32., 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   : 3
   dt: d
   data: [ 90., 0., 48., 0., 90., 32., 0., 0., 1. ]
D2: !!opencv000000000000000e-03 ]
image_size:
   - 96
   - 64
