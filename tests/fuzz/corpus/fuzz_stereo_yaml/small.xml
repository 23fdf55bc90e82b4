<?xml version="1.0"?>
<opencv_storage>
<K1 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    60. 0. 32. 0. 60. 24. 0. 0. 1.</data></K1>
<D1 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -1.2000000000000000e-01 2.0000000000000000e-02
    1.0000000000000000e-03 -5.0000000000000001e-04 0.</data></D1>
<K2 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    60. 0. 32. 0. 60. 24. 0. 0. 1.</data></K2>
<D2 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>4</cols>
  <dt>d</dt>
  <data>
    -1.1000000000000000e-01 1.7999999999999999e-02 0. 0.</data></D2>
<R type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    1. 0. 0. 0. 1. 0. 0. 0. 1.</data></R>
<T type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -5.3700000000000003e-01 2.0000000000000000e-03
    -1.0000000000000000e-03</data></T>
<image_size>
  64 48</image_size>
</opencv_storage>
