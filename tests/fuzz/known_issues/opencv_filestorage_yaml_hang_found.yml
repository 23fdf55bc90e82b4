%YAML:1.0
---%YAML:1.0
--[-
K1: !!opencv-matrix
 
K1: !!opencv-matrix
   rows  ro: